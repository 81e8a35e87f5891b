"""What the double oracle's restricted lap game holds when it stops: every pairing's payoff
and what priced it.

Runs ``solve_lap_oracle`` on one lap case with the given caps and writes, whether it
converged or reached a cap, one JSON file with each round's record and the last restricted
game: both cost matrices, the equilibrium probabilities, and for every pairing (A's plan i,
B's plan j) the end gap, both lap times, energies and arrival delays, and each car's
violations by kind (energy overrun, force excess, eq. 3 intrusion). ``--summary`` prints,
from that file, which kind of violation carries the delays in the support's rows and columns;
with ``--plot PNG`` it also draws both cars' regret over the restricted game: for each rival
plan, how many seconds each of the car's own plans loses against the car's best one.

    python -m experiments.oracle_trace --gap -0.2 --energy-a 0.053 --energy-b 0.048 --max-plans 8 \\
        --out experiments/results/oracle_trace_paper_ds20.json
    python -m experiments.oracle_trace --summary experiments/results/oracle_trace_paper_ds20.json \\
        --plot docs/images/oracle-trace-paper.png
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.common import run


def _trace(args: argparse.Namespace) -> dict[str, Any]:
    from lapmodel.files import write_text
    from lapmodel.nash.lap_game import load_game_params
    from lapmodel.nash.lap_oracle import LapOracle, history_entry
    from lapmodel.nash.oracle import OracleError, OracleOptions, double_oracle
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    params = load_game_params()
    # the caps are checked before the minute of single-car laps and starting responses
    opts = OracleOptions(tol=params.nash_tol_s, max_rounds=args.max_rounds, max_plans=args.max_plans)
    track, vehicle = load_track("zandvoort", args.ds), load_vehicle("inmotion")
    orc = LapOracle(track, vehicle, args.gap, args.energy_a, args.energy_b, params=params,
                    slipstream=not args.no_slipstream)

    def progress(r: Any) -> None:
        print(f"round {r.round}: sets {r.set_sizes}, support {r.support_sizes}, exploitability "
              f"{r.exploitability:.4f} s, {r.time_s:.0f} s", flush=True)

    try:
        sol, status = double_oracle(orc, opts, progress), "solved"
    except OracleError as exc:
        if exc.last is None:
            raise
        sol, status = exc.last, "not_converged"
    pairs = []
    for ia, a in enumerate(sol.plans[0]):
        for ib, b in enumerate(sol.plans[1]):
            pair = orc.pairing(a, b)
            pairs.append({"a": ia, "b": ib, "gap_end_s": pair.gap_end_s,
                          "cost_s": [c.cost_s for c in pair.cars],
                          "lap_time_s": [c.lap_time_s for c in pair.cars],
                          "delay_s": [c.delay_s for c in pair.cars],
                          "energy_used": [c.energy_used for c in pair.cars],
                          "overrun": [c.overrun for c in pair.cars],
                          "force_excess": [c.force_excess for c in pair.cars],
                          "intrusion": [c.intrusion for c in pair.cars]})
    doc = {"status": status, "gap_start_s": args.gap, "energy_budget": [args.energy_a, args.energy_b],
           "ds": track.ds, "slipstream": not args.no_slipstream, "setup_time_s": orc.setup_time_s,
           "exploitability_s": sol.exploitability, "rounds": sol.rounds,
           "history": [history_entry(r) for r in sol.history],
           "labels": [[p.label for p in sol.plans[k]] for k in (0, 1)],
           "plan_lap_time_s": [[p.lap_time_s for p in sol.plans[k]] for k in (0, 1)],
           "probs": [sol.probs[0].tolist(), sol.probs[1].tolist()],
           "costs_s": [sol.costs[0].tolist(), sol.costs[1].tolist()], "pairings": pairs}
    write_text(json.dumps(doc, indent=1), Path(args.out))
    return doc


def _summary(path: Path) -> None:
    doc = json.loads(path.read_text())
    x, y = (np.asarray(p) for p in doc["probs"])
    print(f"{path}: {doc['status']}, {doc['rounds']} rounds, exploitability {doc['exploitability_s']:.3f} s, "
          f"sets {x.size}/{y.size}")
    print("support A:", {i: round(float(x[i]), 3) for i in np.flatnonzero(x > 1e-9)},
          " support B:", {j: round(float(y[j]), 3) for j in np.flatnonzero(y > 1e-9)})
    ahead = [p["gap_end_s"] > 0.0 for p in doc["pairings"]]
    print(f"A ahead at the line in {100 * sum(ahead) / len(ahead):.0f} % of the {len(ahead)} pairings")
    print(f"{'pair':>6} {'gap_end':>8} {'lap A':>8} {'lap B':>8} {'delay A':>8} {'delay B':>8} "
          f"{'overrun A/B (%)':>16} {'excess A/B':>12} {'intrusion A/B':>14}")
    for p in doc["pairings"]:
        if x[p["a"]] > 1e-9 or y[p["b"]] > 1e-9:
            print(f"{'A' + str(p['a']) + ' B' + str(p['b']):>6} {p['gap_end_s']:+8.3f} {p['lap_time_s'][0]:8.3f} "
                  f"{p['lap_time_s'][1]:8.3f} {p['delay_s'][0]:8.3f} {p['delay_s'][1]:8.3f} "
                  f"{100 * p['overrun'][0]:7.3f}/{100 * p['overrun'][1]:<7.3f} "
                  f"{p['force_excess'][0]:5.3f}/{p['force_excess'][1]:<6.3f} "
                  f"{p['intrusion'][0]:6.3f}/{p['intrusion'][1]:<6.3f}")


def _plot(path: Path, png: Path) -> None:
    """Both cars' regret in the restricted game of a trace, side by side, as heatmaps."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from lapmodel.files import write_via

    doc = json.loads(path.read_text())
    cost_a, cost_b = (np.asarray(c, dtype=float) for c in doc["costs_s"])
    x, y = (np.asarray(p) for p in doc["probs"])
    # A picks the row against B's column, B the column against A's row; both minimise cost
    regrets = (cost_a - cost_a.min(axis=0, keepdims=True), cost_b - cost_b.min(axis=1, keepdims=True))
    labels = doc["labels"]
    n_a, n_b = cost_a.shape
    fig = Figure(figsize=(4.2 + 0.9 * n_b, 1.6 + 0.45 * n_a), dpi=120, layout="constrained")
    axes = fig.subplots(1, 2)
    top = max(float(r.max()) for r in regrets)
    for k, (ax, regret) in enumerate(zip(axes, regrets, strict=True)):
        im = ax.imshow(regret, cmap="magma_r", vmin=0.0, vmax=top, aspect="auto")
        for i in range(n_a):
            for j in range(n_b):
                best = regret[i, j] <= 1e-9
                ax.text(j, i, "best" if best else f"{regret[i, j]:.1f}", ha="center", va="center",
                        fontsize=6.5, color="white" if regret[i, j] > 0.5 * top else "black",
                        fontweight="bold" if best else "normal")
        for i in np.flatnonzero(x > 1e-9):
            for j in np.flatnonzero(y > 1e-9):
                ax.add_patch(_box(i, j))
        ax.set_xticks(range(n_b), [f"B{j} {labels[1][j]}" for j in range(n_b)], rotation=40, ha="right", fontsize=7)
        ax.set_yticks(range(n_a), [f"A{i} {labels[0][i]}" for i in range(n_a)], fontsize=7)
        ax.set_xlabel("B's plan")
        ax.set_ylabel("A's plan")
        ax.set_title(("A's regret: against each B plan (column), s lost to A's best row" if k == 0 else
                      "B's regret: against each A plan (row), s lost to B's best column"), fontsize=8)
    fig.colorbar(im, ax=list(axes), label="regret, s of lap-time equivalent", shrink=0.9)
    fig.suptitle(f"the restricted lap game after {doc['rounds']} rounds ({doc['status'].replace('_', ' ')}, exploitability "
                 f"{doc['exploitability_s']:.1f} s); boxed: the restricted equilibrium", fontsize=9)
    write_via(png, lambda tmp: FigureCanvasAgg(fig).print_png(tmp))
    print(f"plot: {png}")


def _box(i: int, j: int) -> Any:
    from matplotlib.patches import Rectangle

    return Rectangle((j - 0.5, i - 0.5), 1.0, 1.0, fill=False, edgecolor="#1f77b4", linewidth=2.0)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.oracle_trace", description=__doc__.splitlines()[0])
    parser.add_argument("--gap", type=float, default=-0.2, help="t_B - t_A at the line, s (default -0.2)")
    parser.add_argument("--energy-a", type=float, default=0.053)
    parser.add_argument("--energy-b", type=float, default=0.048)
    parser.add_argument("--ds", type=float, default=20.0)
    parser.add_argument("--no-slipstream", action="store_true")
    parser.add_argument("--max-rounds", type=int, default=30)
    parser.add_argument("--max-plans", type=int, default=20)
    parser.add_argument("--out", default="experiments/results/oracle_trace.json")
    parser.add_argument("--summary", metavar="FILE", help="print the summary of a trace file instead of solving")
    parser.add_argument("--plot", metavar="PNG", help="with --summary: also draw both cars' regret to PNG")
    args = parser.parse_args(argv)
    if args.plot and not args.summary:
        parser.error("--plot draws a trace file: give it with --summary FILE")
    if args.summary:
        _summary(Path(args.summary))
        if args.plot:
            _plot(Path(args.summary), Path(args.plot))
        return 0
    _trace(args)
    _summary(Path(args.out))
    return 0


if __name__ == "__main__":
    run("oracle_trace", main)

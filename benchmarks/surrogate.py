"""Surrogate speed: microseconds per forward call, per lap and per batched inversion (numpy,
one BLAS thread), and the two-car 45-lap race with the surrogate beside the free-air model.

Baselines, measured in the same run: the free-air lap model's lap and inversion (a table
look-up), the grid inversion (97 candidate budgets, the first
48 evaluated first, a running minimum, interpolation: :func:`_grid_inversion` below), and
the same race on the free-air model. The race is measured as in
benchmarks/race_throughput.py: racesim.race.Race with its in-memory log, no file writes, no
plots; the best of several batches is reported (least disturbed by other jobs). Both cars
run ζ by default, so the figure is the lap model's cost: the scenario's own strategies
(``--strategy scenario``, the shipped PPO policy) add their inference, about 50 µs a decision.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/surrogate.py [--weights STEM|random]

``--weights random`` times a network of the shipped shape (3-32-32-4) with seeded random
weights over the design's domain: the cost depends only on the shapes, so this measures
the speed even where no trained surrogate is shipped. ``--weights random2`` times a surrogate
in two parts of the Stackelberg shapes (the regressor 3-32-32-8 and the order classifier
3-16-16-1, whose boundary crosses the domain), so the inversion also finds the jump.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy loads: one BLAS thread
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from lapmodel.frontier import load_frontier  # noqa: E402
from lapmodel.surrogate.model import load_surrogate  # noqa: E402
from lapmodel.transition import FreeAirLapModel, SurrogateLapModel  # noqa: E402
from racesim.race import Race, make_strategies, prepare  # noqa: E402
from racesim.scenario import load_scenario  # noqa: E402
from strategies.registry import make_strategy  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "zandvoort-45.toml"


def _best_us(fn, n: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def _race_us_per_car_lap(setup, races: int, repeats: int, strategy: str) -> tuple[float, int, int]:
    scenario = setup.scenario

    def seats():
        if strategy == "scenario":
            return make_strategies(scenario)
        return [make_strategy(strategy) for _ in scenario.cars]

    log = Race(setup, seats()).run()
    car_laps = len(log.laps["car"])
    interacting = sum(1 for v in log.laps.get("interacting", []) if v)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(races):
            Race(setup, seats(), seed=i).run()
        best = min(best, (time.perf_counter() - t0) / races)
    return best * 1e6 / car_laps, car_laps, interacting


GRID_BLOCK = 48
"""The grid inversion's first block of candidates (in the paper's race the first candidate
below the target lies among the first 48 of 97)."""


def _grid_inversion(model: SurrogateLapModel, gap: float, leader_energy: float, gap_change: float):
    """The follower's budget by the candidate grid, evaluated block by block: the baseline."""
    if gap > model._hi[0]:
        return model.free.follower_energy_for(gap, leader_energy, gap_change)
    x, t_lead = model._inputs(gap, leader_energy)
    cand, n = model._cand, x.shape[0]
    parts, lo = [], 0
    for hi in (GRID_BLOCK, n):
        parts.append(model._changes(x, t_lead, lo, hi))
        lo = hi
        if parts[-1].min() < gap_change:
            break
    change = np.minimum.accumulate(np.concatenate(parts) if len(parts) > 1 else parts[0])
    if gap_change >= change[0]:
        return float(cand[0]), gap_change > change[0]
    if lo == n and gap_change <= change[-1]:
        return float(cand[-1]), gap_change < change[-1]
    return float(np.interp(-gap_change, -change, cand[:lo])), False


def _random_surrogate(two_part: bool = False):
    from lapmodel.surrogate.dataset import Design
    from lapmodel.surrogate.model import Surrogate

    rng, d = np.random.default_rng(0), Design()

    def layers(sizes):
        return tuple((rng.normal(0, 0.3, (sizes[i + 1], sizes[i])), rng.normal(0, 0.1, sizes[i + 1]))
                     for i in range(len(sizes) - 1))

    lo = np.array([d.gap_s[0], d.leader_energy[0], d.follower_energy[0]])
    hi = np.array([d.gap_s[1], d.leader_energy[1], d.follower_energy[1]])
    # small residuals (ms, 1e-5) so the race stays a race
    std = np.array([1e-3, 1e-3, 1e-5, 1e-5] * (2 if two_part else 1))
    classifier = ()
    if two_part:  # a logit that rises with the follower's budget, crossing zero mid-domain
        classifier = layers((3, 16, 16, 1))
        (w0, b0), mid, (w2, b2) = classifier
        w0 = w0.copy()
        w0[:, 2] = np.abs(w0[:, 2]) + 1.0
        w2 = np.abs(w2)
        classifier = ((w0, b0), (np.abs(mid[0]), mid[1]), (w2, b2 - float(w2.sum()) * 0.2))
    return Surrogate(layers((3, 32, 32, 8 if two_part else 4)), lo, hi, np.zeros(len(std)), std, d.dt_free_s,
                     {"track": "zandvoort", "vehicle": "inmotion"}, classifier)


def _rows_per_inversion(sur: SurrogateLapModel, cases: list[tuple[float, float, float]]) -> dict[str, float]:
    """Network rows the root-find evaluates per call on ``cases``, by network: the order
    classifier's logit, the staying branch (4 outputs) and the passing one (8: both branches,
    for the hold). Counted by running the kernels' Python sources (``py_func``) with a counter
    on the row; the module's compiled kernels are put back afterwards."""
    from lapmodel.surrogate import kernels

    names = ("_lap_time", "_energy_for_time", "_tanh", "_branch", "_branch_outputs", "_band_budget",
             "_change_at", "_logit_at", "_boundary", "_root_on", "invert", "_forward")
    compiled = {name: getattr(kernels, name) for name in names}
    classifier_shapes = sur._invert_args[8]
    counts = {"classifier": 0, "staying branch": 0, "passing branch": 0}
    forward = compiled["_forward"].py_func

    def counted(g, e_l, e_f, flat, shapes, h, nxt, first, n_last):  # type: ignore[no-untyped-def]
        if shapes is classifier_shapes:
            counts["classifier"] += 1
        else:
            counts["passing branch" if n_last == 8 else "staying branch"] += 1
        return forward(g, e_l, e_f, flat, shapes, h, nxt, first, n_last)

    try:
        for name in names[:-1]:
            setattr(kernels, name, compiled[name].py_func)
        kernels._forward = counted
        for c in cases:
            kernels.invert(*c, *sur._invert_args)
    finally:
        for name, fn in compiled.items():
            setattr(kernels, name, fn)
    return {k: v / len(cases) for k, v in counts.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", default=None,
                    help="surrogate stem (default: the shipped one), or random / random2 (module docstring)")
    ap.add_argument("--calls", type=int, default=20000, help="calls per timed batch")
    ap.add_argument("--races", type=int, default=30, help="races per timed batch")
    ap.add_argument("--repeats", type=int, default=5, help="timed batches (best is reported)")
    ap.add_argument("--strategy", default="zeta",
                    help="strategy of both cars in the race (default zeta: the lap model's cost, not a "
                         "policy's inference; 'scenario': the scenario's own strategies)")
    args = ap.parse_args()

    s = (_random_surrogate(args.weights == "random2") if args.weights in ("random", "random2")
         else load_surrogate(args.weights))
    frontier = load_frontier(s.meta.get("track") or "zandvoort", s.meta.get("vehicle") or "inmotion")
    sur, free = SurrogateLapModel(frontier, s), FreeAirLapModel(frontier)
    n, r = args.calls, args.repeats
    layers = [int(s.weights[0][0].shape[1])] + [int(w.shape[0]) for w, _ in s.weights]
    if s.two_part:
        layers = f"{layers} with the order classifier {[3] + [int(w.shape[0]) for w, _ in s.classifier]}"
    fwd = _best_us(lambda: s.residual_one(0.5, 0.06, 0.061), n, r)
    lap_s = _best_us(lambda: sur.lap(0.5, 0.06, 0.061), n, r)
    lap_f = _best_us(lambda: free.lap(0.5, 0.06, 0.061), n, r)
    # the inversion on targets a race asks for: gaps and leader budgets across the domain,
    # gap changes from a pass to dropping back, the same cases for both methods
    rng = np.random.default_rng(0)
    cases = [(float(rng.uniform(0.0, s.x_hi[0])), float(rng.uniform(0.04, 0.08)), float(rng.uniform(-1.5, 0.5)))
             for _ in range(200)]
    inv_grid = inv_root = float("inf")
    for _ in range(r):  # alternate, so both see the same load
        inv_grid = min(inv_grid, _best_us(lambda: [_grid_inversion(sur, *c) for c in cases], 1, 1) / len(cases))
        inv_root = min(inv_root, _best_us(lambda: [sur.follower_energy_for(*c) for c in cases], 1, 1) / len(cases))
    inv_f = _best_us(lambda: free.follower_energy_for(0.5, 0.06, -0.3), n // 10, r)
    print(f"surrogate MLP {layers}, tanh; numpy, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(f"forward call, batch 1:            {fwd:7.2f} us   (target <= 10 us)")
    print(f"surrogate lap():                  {lap_s:7.2f} us   free-air lap(): {lap_f:6.2f} us   ratio {lap_s / lap_f:5.1f}")
    print(f"inversion, grid ({sur._cand.size} budgets):    {inv_grid:7.2f} us   root-find: {inv_root:6.2f} us   "
          f"ratio grid / root-find {inv_grid / inv_root:4.2f}   (target <= 15 us)")
    print(f"free-air inversion:               {inv_f:7.2f} us")
    per_call = _rows_per_inversion(sur, cases)
    print(f"network rows per root-find call:  {sum(per_call.values()):7.2f}   (" +
          ", ".join(f"{k} {v:.2f}" for k, v in per_call.items()) + ")")
    base = prepare(load_scenario(SCENARIO))
    # the same prepared race with the surrogate (these weights) as its lap model
    with_sur = dataclasses.replace(base, info=dataclasses.replace(base.info, lap_model=sur))
    setups = [("free", base), ("surrogate", with_sur)]
    if s.two_part:  # beside it, the race on the one-part surrogate of the follower's answer
        follower = SurrogateLapModel(frontier, load_surrogate(method="follower"))
        setups.append(("follower", dataclasses.replace(base, info=dataclasses.replace(base.info, lap_model=follower))))
    rows = [(kind, *_race_us_per_car_lap(setup, args.races, r, args.strategy)) for kind, setup in setups]
    for kind, us, laps, inter in rows:
        print(f"race {SCENARIO.name} ({laps} car-laps, {inter} interacting, strategy {args.strategy}), "
              f"lap_model={kind:9s}: {us:6.2f} us/car-lap")
    print(f"ratio surrogate race / free-air race: {rows[1][1] / rows[0][1]:.2f}   (target: <= 40 us/car-lap)")
    if s.two_part:
        print(f"ratio surrogate race / follower-surrogate race: {rows[1][1] / rows[2][1]:.2f}")


if __name__ == "__main__":
    main()

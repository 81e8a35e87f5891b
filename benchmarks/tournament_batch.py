"""A tournament of this tree against one of a baseline tree, end to end, in one run.

Runs ``racesim tournament SCENARIO --races R --workers W --json`` as a user would, once with
this source tree first on ``PYTHONPATH`` and once with the baseline's (a checkout of another
commit: ``git archive COMMIT | tar -x -C DIR``), alternating, best of ``--repeats`` wall
times each, after one warm-up run of each (which also keeps each tree's prepared race,
racesim/setup_cache.py). Prints both times and the baseline's over this tree's; then, as a
check that the two agree, every off-diagonal cell whose win rate lies outside the other
tree's Wilson 95 % interval (the two trees race the same seeds; the races differ only where
the code does).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/tournament_batch.py --baseline /tmp/base \\
        [--scenario scenarios/paper-eval.toml] [--races 1000] [--workers 2] [--repeats 1]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]


def run(tree: Path, scenario: Path, races: int, workers: int) -> tuple[float, float, dict]:
    """(wall s, CPU s of the command and its workers, the --json result) of one tournament
    with ``tree`` first on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-c", "import sys; from racesim.cli import main; sys.exit(main())",
               "tournament", str(scenario), "--races", str(races), "--workers", str(workers),
               "--out", out, "--json"]
        t0, c0 = time.perf_counter(), _children_cpu()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree, check=False)
        wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise SystemExit(f"{tree}: tournament failed ({proc.returncode}): {proc.stderr.strip()[-400:]}")
    return wall, cpu, json.loads(proc.stdout)


def _children_cpu() -> float:
    """User + system CPU of every finished child process (the workers' too: each is waited for)."""
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def outside(a: dict, b: dict) -> list[str]:
    """Cells of ``a`` whose win rate lies outside ``b``'s 95 % interval."""
    names, bad = a["strategies"], []
    for i, row in enumerate(names):
        for j, col in enumerate(names):
            if i == j or a["win_rate"][i][j] is None or b["ci95"][i][j][0] is None:
                continue
            lo, hi = b["ci95"][i][j]
            if not lo - 1e-12 <= a["win_rate"][i][j] <= hi + 1e-12:
                bad.append(f"{row} vs {col}: {a['win_rate'][i][j]:.3f} outside [{lo:.3f}, {hi:.3f}]")
    return bad


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, required=True, help="the baseline's source tree")
    ap.add_argument("--scenario", type=Path, default=HERE / "scenarios" / "paper-eval.toml")
    ap.add_argument("--races", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args()
    if args.races < 1 or args.workers < 1 or args.repeats < 1:
        ap.error("--races, --workers and --repeats must be >= 1")
    if not (args.baseline / "racesim" / "cli.py").is_file():
        ap.error(f"--baseline: {args.baseline} is not a racesim source tree")
    scenario = args.scenario.resolve()
    trees = {"baseline": args.baseline.resolve(), "this tree": HERE}
    for tree in trees.values():
        run(tree, scenario, 1, 1)  # warm-up: imports cached, the prepared race kept
    best = dict.fromkeys(trees, float("inf"))
    best_cpu = dict.fromkeys(trees, float("inf"))
    results: dict[str, dict] = {}
    for _ in range(args.repeats):
        for name, tree in trees.items():
            wall, cpu, results[name] = run(tree, scenario, args.races, args.workers)
            best[name] = min(best[name], wall)
            best_cpu[name] = min(best_cpu[name], cpu)
    print(f"racesim tournament {scenario.name} --races {args.races} --workers {args.workers}, "
          f"best of {args.repeats}: wall time, and CPU time of the command and its workers")
    for name, tree in trees.items():
        print(f"  {name:<10} {best[name]:8.2f} s wall {best_cpu[name]:8.2f} s CPU   ({tree})")
    # on a shared host the wall time moves with the neighbours' load; the CPU time much less
    print(f"ratio baseline / this tree: {best['baseline'] / best['this tree']:.2f} wall, "
          f"{best_cpu['baseline'] / best_cpu['this tree']:.2f} CPU   (target >= 1.5, wall)")
    bad = outside(results["this tree"], results["baseline"]) + outside(results["baseline"], results["this tree"])
    print("win rates: every cell inside the other tree's 95 % interval" if not bad
          else "win rates outside the other's 95 % interval:\n  " + "\n  ".join(bad))


if __name__ == "__main__":
    main()

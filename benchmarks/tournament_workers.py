"""Tournament speed-up: `racesim tournament --workers 2` against `--workers 1`, end to end.

The command as a user runs it (imports, preparing the physics, the races, the outputs),
on scenarios/tournament.toml with ``--races`` per pair (5 strategies: 15 pairs), timed by
the wall clock from start to exit. The baseline, measured in the same run, is the same
command with one worker; the figure is its wall time over that of ``--workers N``
(target: >= 1.6 with 2 workers on 2 cores). The two are run alternately, best of
``--repeats`` each, and the results must be the same file (races.parquet, byte for byte).
Each is also run with one race per pair: that time (start-up, physics, outputs, the
heatmap) does not grow with the races, and the rest is the races' own time, whose speed-up
is printed too (Amdahl: the command's speed-up cannot exceed what the fixed part allows).

Each command runs in a session of its own; when it has exited, no process of that
session may be left (a worker that outlived the command would be listed here and fail
the check).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/tournament_workers.py [--races 67]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "tournament.toml"
TARGET = 1.6


def _left_behind(session: int) -> list[int]:
    """Processes still in the session ``session`` (by /proc, where there is one)."""
    left = []
    for entry in Path("/proc").glob("[0-9]*"):
        try:
            if os.getsid(int(entry.name)) == session:
                left.append(int(entry.name))
        except (ProcessLookupError, PermissionError):
            continue
    return left


def run(workers: int, races: int, out: Path) -> tuple[float, str, list[int]]:
    """(wall s, sha256 of races.parquet, processes left behind) of one command."""
    cmd = [sys.executable, "-m", "racesim.cli", "tournament", str(SCENARIO), "--races", str(races),
           "--workers", str(workers), "--out", str(out), "--json"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                            start_new_session=True)
    _, err = proc.communicate()
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"tournament --workers {workers} failed: {err.decode()[-500:]}")
    left = _left_behind(proc.pid)
    for pid in left:  # clean up what the check found, then report it
        os.kill(pid, signal.SIGKILL)
    digest = hashlib.sha256((out / "races.parquet").read_bytes()).hexdigest()
    return wall, digest, left


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--races", type=int, default=67, help="races per pair (15 pairs: 67 is 1005 races)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2, help="runs of each (best is reported)")
    args = ap.parse_args()
    best = {1: float("inf"), args.workers: float("inf")}
    fixed = dict(best)
    digests, left = set(), []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for w in (1, args.workers):
                wall, digest, stray = run(w, args.races, Path(tmp) / f"w{w}_{r}")
                best[w] = min(best[w], wall)
                digests.add(digest)
                left += stray
                # the same command with one race per pair: what does not grow with the races
                wall, _, stray = run(w, 1, Path(tmp) / f"w{w}_{r}_one")
                fixed[w] = min(fixed[w], wall)
                left += stray
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    ratio = best[1] / best[args.workers]
    print(f"tournament: {SCENARIO.name}, {args.races} races per pair x 15 pairs; load average {load} "
          f"on {os.cpu_count()} cores; wall time, best of {args.repeats}")
    print(f"--workers 1: {best[1]:.2f} s   --workers {args.workers}: {best[args.workers]:.2f} s   "
          f"speed-up {ratio:.2f} (target >= {TARGET:g}: {'met' if ratio >= TARGET else 'NOT met'})")
    racing = {w: best[w] - fixed[w] for w in best}
    print(f"with one race per pair (15 races): --workers 1 {fixed[1]:.2f} s, --workers {args.workers} "
          f"{fixed[args.workers]:.2f} s; the rest, the races' own time: {racing[1]:.2f} s against "
          f"{racing[args.workers]:.2f} s, speed-up {racing[1] / racing[args.workers]:.2f}")
    print(f"races.parquet the same for every run: {'yes' if len(digests) == 1 else 'NO'}; "
          f"processes left behind: {len(left)}")


if __name__ == "__main__":
    main()

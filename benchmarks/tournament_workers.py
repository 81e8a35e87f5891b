"""Tournament speed-up: `racesim tournament --workers 2` against `--workers 1`, end to end.

The command as a user runs it (imports, preparing the physics, the races, the outputs),
on scenarios/tournament.toml with ``--races`` per pair (5 strategies: 15 pairs), timed by
the wall clock from start to exit. The baseline, measured in the same run, is the same
command with one worker; the figure is its wall time over that of ``--workers N``
(target: >= 1.6 with 2 workers on 2 cores). The two are run alternately, best of
``--repeats`` each, and the results must be the same file (races.parquet, byte for byte).
The ratio of each round's two runs, back to back, is printed too, with their median: on a
machine whose speed drifts from minute to minute the best of each can come from different
minutes, a round's two runs share theirs.
Each is also run with one race per pair: that time (start-up, physics, outputs, the
heatmap) does not grow with the races, and the rest is the races' own time, whose speed-up
is printed too (Amdahl: the command's speed-up cannot exceed what the fixed part allows).

The machine's own ceiling is measured in the same run: two ``--workers 1`` commands started
together, against one alone. Their combined throughput over one's is the most any split of
the work over two processes can gain on this machine (two cores that slow each other down,
as shared or virtual cores do, give less than 2).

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
import statistics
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


def _start(workers: int, races: int, out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "racesim.cli", "tournament", str(SCENARIO), "--races", str(races),
           "--workers", str(workers), "--out", str(out), "--json"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
                            start_new_session=True)


def _finish(proc: subprocess.Popen, workers: int, out: Path) -> tuple[str, list[int]]:
    """(sha256 of races.parquet, processes left behind) of a command that has exited."""
    _, err = proc.communicate()
    if proc.returncode != 0:
        raise SystemExit(f"tournament --workers {workers} failed: {err.decode()[-500:]}")
    left = _left_behind(proc.pid)
    for pid in left:  # clean up what the check found, then report it
        os.kill(pid, signal.SIGKILL)
    return hashlib.sha256((out / "races.parquet").read_bytes()).hexdigest(), left


def run(workers: int, races: int, out: Path) -> tuple[float, str, list[int]]:
    """(wall s, sha256 of races.parquet, processes left behind) of one command."""
    t0 = time.perf_counter()
    proc = _start(workers, races, out)
    digest, left = _finish(proc, workers, out)
    return time.perf_counter() - t0, digest, left


def run_pair(races: int, out: Path) -> tuple[float, set[str], list[int]]:
    """Two ``--workers 1`` commands at once: (wall s until both exited, digests, left behind)."""
    t0 = time.perf_counter()
    procs = [_start(1, races, out / str(k)) for k in range(2)]
    done = [_finish(p, 1, out / str(k)) for k, p in enumerate(procs)]
    return time.perf_counter() - t0, {d for d, _ in done}, [pid for _, left in done for pid in left]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--races", type=int, default=67, help="races per pair (15 pairs: 67 is 1005 races)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=2, help="runs of each (best is reported)")
    args = ap.parse_args()
    best = {1: float("inf"), args.workers: float("inf")}
    fixed = dict(best)
    pair = float("inf")
    digests, left = set(), []
    rounds: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            walls = {}
            for w in (1, args.workers):
                wall, digest, stray = run(w, args.races, Path(tmp) / f"w{w}_{r}")
                best[w] = min(best[w], wall)
                walls[w] = wall
                digests.add(digest)
                left += stray
                # the same command with one race per pair: what does not grow with the races
                wall, _, stray = run(w, 1, Path(tmp) / f"w{w}_{r}_one")
                fixed[w] = min(fixed[w], wall)
                left += stray
            rounds.append(walls[1] / walls[args.workers])
            wall, found, stray = run_pair(args.races, Path(tmp) / f"pair_{r}")
            pair = min(pair, wall)
            digests |= found
            left += stray
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    ratio = best[1] / best[args.workers]
    print(f"tournament: {SCENARIO.name}, {args.races} races per pair x 15 pairs; load average {load} "
          f"on {os.cpu_count()} cores; wall time, best of {args.repeats}")
    print(f"--workers 1: {best[1]:.2f} s   --workers {args.workers}: {best[args.workers]:.2f} s   "
          f"speed-up {ratio:.2f} (target >= {TARGET:g}: {'met' if ratio >= TARGET else 'NOT met'})")
    print(f"round by round (the two runs back to back): speed-up "
          f"{', '.join(f'{x:.2f}' for x in rounds)}; median {statistics.median(rounds):.2f}")
    racing = {w: best[w] - fixed[w] for w in best}
    print(f"with one race per pair (15 races): --workers 1 {fixed[1]:.2f} s, --workers {args.workers} "
          f"{fixed[args.workers]:.2f} s; the rest, the races' own time: {racing[1]:.2f} s against "
          f"{racing[args.workers]:.2f} s, speed-up {racing[1] / racing[args.workers]:.2f}")
    print(f"the machine's ceiling: two --workers 1 commands at once took {pair:.2f} s, "
          f"{2 * best[1] / pair:.2f}x the throughput of one (2 on two cores that do not slow each other)")
    print(f"races.parquet the same for every run: {'yes' if len(digests) == 1 else 'NO'}; "
          f"processes left behind: {len(left)}")


if __name__ == "__main__":
    main()

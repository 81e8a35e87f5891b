"""CLI start-up: wall time of short `racesim` commands, against a bare Python start.

Each command runs ``--repeats`` times in a fresh subprocess (round robin, so a change in
the machine's load hits every command alike) and the median wall time is printed beside
the median of ``python -c "pass"`` measured in the same run, and their ratio. The commands:

* ``python -c "import racesim.cli"``: the console script's own module;
* ``racesim --help``: every command group registered, nothing run;
* ``racesim run scenarios/zandvoort-45.toml --out TMP``: one race on the free-air lap
  model (shipped frontier), its logs and plot;
* ``racesim advise --help``.

What start-up costs is mostly imports (``python -X importtime -c "import racesim.cli"``
shows them); the heavy ones (CasADi, scipy.signal, Rerun, torch, matplotlib) are imported
only by the functions that use them. The subprocesses import the checkout this script is
in (it is put first on PYTHONPATH), so an older checkout can be measured with its own copy.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/cli_startup.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def racesim_command() -> list[str]:
    """The `racesim` console script next to this Python, else ``python -m racesim.cli``."""
    script = Path(sys.executable).parent / "racesim"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "racesim.cli"]


def commands(out_dir: Path) -> dict[str, list[str]]:
    racesim = racesim_command()
    return {
        'python -c "pass" (baseline)': [sys.executable, "-c", "pass"],
        'python -c "import racesim.cli"': [sys.executable, "-c", "import racesim.cli"],
        "racesim --help": [*racesim, "--help"],
        "racesim run zandvoort-45": [*racesim, "run", "scenarios/zandvoort-45.toml", "--out", str(out_dir)],
        "racesim advise --help": [*racesim, "advise", "--help"],
    }


def wall_time(cmd: list[str], env: dict[str, str]) -> float:
    """Seconds from start to exit of ``cmd`` (run in the repository root); fails loudly."""
    start = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    elapsed = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited with {done.returncode}:\n{done.stderr}")
    return elapsed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs of each command (default 5)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats: must be >= 1")
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"),
           "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)}
    out_dir = Path(tempfile.mkdtemp(prefix="racesim-startup-"))
    try:
        cmds = commands(out_dir / "run")
        times: dict[str, list[float]] = {name: [] for name in cmds}
        for cmd in cmds.values():  # one untimed warm-up each (page cache, .pyc files)
            wall_time(cmd, env)
        for _ in range(args.repeats):
            for name, cmd in cmds.items():
                times[name].append(wall_time(cmd, env))
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)
    base = statistics.median(next(iter(times.values())))
    print(f"{ROOT}: median of {args.repeats} runs each; load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    width = max(map(len, times))
    print(f"{'command':<{width}}  {'median s':>8}  {'min s':>6}  {'x baseline':>10}")
    for name, ts in times.items():
        med = statistics.median(ts)
        print(f"{name:<{width}}  {med:8.3f}  {min(ts):6.3f}  {med / base:10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

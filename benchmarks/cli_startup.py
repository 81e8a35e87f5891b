"""CLI start-up: wall time of short `racesim` commands, against a bare Python start.

Each command runs ``--repeats`` times in a fresh subprocess (round robin, so a change in
the machine's load hits every command alike) and the median wall time is printed beside
the median of ``python -c "pass"`` measured in the same run, and their ratio. The commands:

* ``python -c "import racesim.cli"``: the console script's own module;
* ``racesim --help``: every command group registered, nothing run;
* ``racesim run scenarios/zandvoort-45.toml --out TMP``: the paper's race (the shipped
  policy on the surrogate), its logs and plot;
* the same with ``--rrd TMP/race.rrd``, the README's main job: also its Rerun replay;
* ``racesim advise --help``;
* ``racesim advise scenarios/state-example.toml --car B --rollouts 20``: the pit wall's
  command with a tenth of its rollouts, so that start-up is most of it.

The two commands that race run twice: on the prepared race kept from the warm-up run
(racesim/setup_cache.py), and with ``RACESIM_SETUP_CACHE=0``, preparing it afresh (SciPy's
import, the track's spline, ζ's table), the baseline of the first. The kept setups go to a
temporary cache directory of this run.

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


AFRESH = {"RACESIM_SETUP_CACHE": "0"}


def commands(out_dir: Path) -> dict[str, tuple[list[str], dict[str, str]]]:
    """name -> (command, environment variables it adds)."""
    racesim = racesim_command()
    run = [*racesim, "run", "scenarios/zandvoort-45.toml", "--out", str(out_dir)]
    advise = [*racesim, "advise", "scenarios/state-example.toml", "--car", "B", "--rollouts", "20", "--json"]
    return {
        'python -c "pass" (baseline)': ([sys.executable, "-c", "pass"], {}),
        'python -c "import racesim.cli"': ([sys.executable, "-c", "import racesim.cli"], {}),
        "racesim --help": ([*racesim, "--help"], {}),
        "racesim run zandvoort-45": (run, {}),
        "racesim run zandvoort-45, prepared afresh": (run, AFRESH),
        "racesim run zandvoort-45 --rrd (the main job)": ([*run, "--rrd", str(out_dir / "race.rrd")], {}),
        "racesim advise --help": ([*racesim, "advise", "--help"], {}),
        "racesim advise state-example, 20 rollouts": (advise, {}),
        "racesim advise state-example, 20 rollouts, prepared afresh": (advise, AFRESH),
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
    env["RACESIM_CACHE_DIR"] = str(out_dir / "cache")
    try:
        cmds = commands(out_dir / "run")
        times: dict[str, list[float]] = {name: [] for name in cmds}
        for cmd, extra in cmds.values():  # one untimed warm-up each (page cache, .pyc files, kept setups)
            wall_time(cmd, {**env, **extra})
        for _ in range(args.repeats):
            for name, (cmd, extra) in cmds.items():
                times[name].append(wall_time(cmd, {**env, **extra}))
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
    for name in times:
        if name.endswith(", prepared afresh"):
            kept = name.removesuffix(", prepared afresh")
            saved = statistics.median(times[name]) - statistics.median(times[kept])
            print(f"{kept}: the kept setup saves {saved:.3f} s, "
                  f"{statistics.median(times[name]) / statistics.median(times[kept]):.2f}x faster than afresh")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Run the benchmarks and write docs/benchmarks.md: one table, each figure beside its baseline.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python benchmarks/report.py            # about 10 min
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/report.py --quick --out /tmp/b.md   # about 2 min

Every script below measures its figure against a baseline in the same run (the scripts'
docstrings say which); this one runs them one after another, reads the figure, the baseline
and their ratio from what each prints, and writes one row per figure, with the commit, the
date, the machine (cores, CPU model) and its load. ``--quick`` runs each with fewer
repeats: a check that the report works, not figures to quote. A script that fails is a row
saying so, and the report's exit status is 1.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from lapmodel.files import write_text  # noqa: E402

Row = tuple[str, str, str, str]
"""(what, figure, baseline, ratio) as the table shows them."""


@dataclass(frozen=True)
class Bench:
    """One benchmark script: its arguments in full and quick runs, and how to read its rows."""

    script: str
    full: tuple[str, ...]
    quick: tuple[str, ...]
    rows: Callable[[str], list[Row]]


def _find(pattern: str, text: str) -> re.Match[str]:
    found = re.search(pattern, text, re.MULTILINE)
    if found is None:
        raise ValueError(f"no line matches {pattern!r}")
    return found


def _lap_ocp(out: str) -> list[Row]:
    rows = []
    for ds in ("10", "5"):
        part = out[out.index(f"ds = {ds} m"):]
        cold = float(_find(r"cold_solve_7pct\s+wall\s+\S+ s\s+cpu\s+([\d.]+) s", part).group(1))
        warm = float(_find(r"warm_resolve_7pct\s+wall\s+\S+ s\s+cpu\s+([\d.]+) s", part).group(1))
        rows.append((f"lap OCP, ds {ds} m: re-solve at 7 % warm-started from the 6 % lap (CPU)",
                     f"{warm:.2f} s", f"cold solve at 7 %: {cold:.2f} s", f"{warm / cold:.2f}"))
    return rows


def _race_throughput(out: str) -> list[Row]:
    rows = []
    for m in re.finditer(r"^(.+?)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+<=", out, re.MULTILINE):
        what, ours, bare, ratio = m.groups()
        rows.append((f"race, {what.strip()}: CPU per car-lap", f"{float(ours):.1f} µs",
                     f"bare SimPy: {float(bare):.2f} µs", ratio))
    if not rows:
        raise ValueError("no configuration row")
    return rows


def _policy_forward(out: str) -> list[Row]:
    m = _find(r"plain forward pass\s+([\d.]+) us\s+mean_rows, one row\s+([\d.]+) us \(ratio [\d.]+\)\s+"
              r"mean_rows, (\d+) rows\s+([\d.]+) us a row", out)
    plain, one, n, row = float(m.group(1)), float(m.group(2)), m.group(3), float(m.group(4))
    return [("the policy's decision, one observation (NumpyActor.mean_rows, padded)", f"{one:.1f} µs",
             f"plain forward pass: {plain:.1f} µs", f"{one / plain:.2f}"),
            (f"the policy's decisions, {n} observations in one call, per row", f"{row:.2f} µs",
             f"one observation: {one:.1f} µs", f"{row / one:.2f}")]


def _race_start(out: str) -> list[Row]:
    rows = []
    for m in re.finditer(r"^\s+(.+?)\s+seed raced before\s+([\d.]+) us\s+new seed\s+([\d.]+) us\s+ratio", out,
                         re.MULTILINE):
        what, kept, new = m.group(1), float(m.group(2)), float(m.group(3))
        rows.append((f"start of a race from a state, {what}, on a seed raced before", f"{kept:.0f} µs",
                     f"a new seed: {new:.0f} µs", f"{kept / new:.2f}"))
    if not rows:
        raise ValueError("no start-up row")
    return rows


def _zeta_plan(out: str) -> list[Row]:
    m = _find(r"reference\(\) ([\d.]+) µs/call; one Bellman step at the query ([\d.]+) µs", out)
    ref, step = float(m.group(1)), float(m.group(2))
    return [("ζ's reference() at a lap start (the 45-lap table)", f"{ref:.1f} µs",
             f"one Bellman step there: {step:.1f} µs", f"{ref / step:.2f}")]


def _cli_startup(out: str) -> list[Row]:
    medians = {m.group(1): float(m.group(2)) for m in
               re.finditer(r"^(\S.*?)\s{2,}([\d.]+)\s+([\d.]+)\s+([\d.]+)$", out, re.MULTILINE)}
    if len(medians) < 2:
        raise ValueError("no command row")
    base_name, base = next(iter(medians.items()))
    rows = []
    for name, median in list(medians.items())[1:]:
        afresh = medians.get(f"{name}, prepared afresh")
        if name.endswith(", prepared afresh"):
            continue
        if afresh is None:
            rows.append((f"{name}: wall time (median)", f"{median:.2f} s",
                         f"{base_name.removesuffix(' (baseline)')}: {base:.3f} s", f"{median / base:.1f}"))
        else:  # the kept setup is what it saves
            rows.append((f"{name}, on the kept setup: wall time (median)", f"{median:.2f} s",
                         f"prepared afresh (RACESIM_SETUP_CACHE=0): {afresh:.2f} s", f"{median / afresh:.2f}"))
    return rows


def _tournament(out: str) -> list[Row]:
    m = _find(r"--workers 1: ([\d.]+) s\s+--workers (\d+): ([\d.]+) s\s+speed-up ([\d.]+)", out)
    races = _find(r"(\d+) races per pair x 15 pairs", out).group(1)
    return [(f"`racesim tournament`, {int(races) * 15} races, --workers {m.group(2)} (wall)",
             f"{float(m.group(3)):.2f} s", f"--workers 1: {float(m.group(1)):.2f} s",
             f"{float(m.group(3)) / float(m.group(1)):.2f}")]


def _advise(out: str) -> list[Row]:
    rows = []
    race = float(_find(r"baseline: one race from the state, in-process: ([\d.]+) ms wall", out).group(1))
    for m in re.finditer(r"^advise, (\d+) process\(es\): .*?= (\d+) rollouts in ([\d.]+) s wall.*?"
                         r"ratio to the baseline ([\d.]+)", out, re.MULTILINE):
        n, total, wall, ratio = m.groups()
        rows.append((f"`racesim advise` rollouts, {n} process(es), in-process (wall)", f"{float(wall):.2f} s",
                     f"{total} races one after another at {race:.2f} ms each", ratio))
    if not rows:
        raise ValueError("no advise row")
    return rows


def _surrogate(out: str) -> list[Row]:
    m = _find(r"surrogate lap\(\):\s+([\d.]+) us\s+free-air lap\(\):\s+([\d.]+) us", out)
    rows = [("surrogate lap(), one call", f"{float(m.group(1)):.1f} µs",
             f"free-air lap(): {float(m.group(2)):.2f} µs", f"{float(m.group(1)) / float(m.group(2)):.1f}")]
    inv = _find(r"inversion, grid \((\d+) budgets\):\s+([\d.]+) us\s+root-find:\s+([\d.]+) us", out)
    grid, root = float(inv.group(2)), float(inv.group(3))
    rows.append(("surrogate inversion (budget for a gap target), root-find", f"{root:.1f} µs",
                 f"grid of {inv.group(1)} budgets: {grid:.1f} µs", f"{root / grid:.2f}"))
    return rows


BENCHES: tuple[Bench, ...] = (
    Bench("lap_ocp.py", (), (), _lap_ocp),
    Bench("race_throughput.py", ("--races", "50", "--repeats", "5"), ("--races", "5", "--repeats", "1"),
          _race_throughput),
    Bench("surrogate.py", (), ("--calls", "2000", "--races", "3", "--repeats", "1"), _surrogate),
    Bench("policy_forward.py", (), ("--calls", "500", "--repeats", "2"), _policy_forward),
    Bench("race_start.py", (), ("--races", "10", "--repeats", "2"), _race_start),
    Bench("zeta_plan.py", (), (), _zeta_plan),
    Bench("tournament_workers.py", ("--repeats", "3"), ("--races", "3", "--repeats", "1"), _tournament),
    Bench("advise.py", ("--no-cli",), ("--rollouts", "20", "--workers", "1", "--no-cli"), _advise),
    Bench("cli_startup.py", (), ("--repeats", "1"), _cli_startup),
)


def cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo), else what the platform says."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def commit() -> str:
    """The checked-out commit, with ``+changes`` when the work tree differs from it."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    head = git("rev-parse", "--short=12", "HEAD") or "unknown"
    return head + ("+changes" if git("status", "--porcelain", "--untracked-files=no") else "")


def run(bench: Bench, quick: bool) -> tuple[list[Row], str, float]:
    """(rows, the command as run, wall seconds) of one script."""
    args = bench.quick if quick else bench.full
    command = f"python benchmarks/{bench.script}{' ' if args else ''}{' '.join(args)}"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / bench.script), *args], cwd=ROOT,
                          capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return [(bench.script, "failed", f"exit status {done.returncode}: {last}", "")], command, wall
    try:
        return bench.rows(done.stdout), command, wall
    except ValueError as exc:
        return [(bench.script, "failed", f"its output could not be read ({exc})", "")], command, wall


def report(quick: bool, only: list[str] | None = None) -> tuple[str, bool]:
    """The page's text, and whether every script ran."""
    started, sha = datetime.now(UTC), commit()  # what is measured: the tree as it is now
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    lines, ok = [], True
    for bench in BENCHES:
        if only and bench.script.removesuffix(".py") not in only:
            continue
        rows, command, wall = run(bench, quick)
        ok = ok and not any(r[1] == "failed" for r in rows)
        for what, figure, baseline, ratio in rows:
            lines.append(f"| {what} | {figure} | {baseline} | {ratio} | `{command}` |")
        print(f"{bench.script}: {len(rows)} rows in {wall:.0f} s", file=sys.stderr)
    head = [
        "# Benchmarks",
        "",
        "Written by `benchmarks/report.py`" + (" --quick (fewer repeats: not figures to quote)" if quick else "")
        + "; rerun it to check.",
        "Each figure is measured against the baseline beside it in the same run of its script",
        "(the ratio is figure / baseline; the scripts' docstrings say what is timed).",
        "",
        f"- commit: {sha}",
        f"- date: {started:%Y-%m-%d %H:%M} UTC",
        f"- machine: {os.cpu_count()} cores, {cpu_model()}; load average {load} at the start",
        f"- Python {platform.python_version()}, OMP_NUM_THREADS=1, OPENBLAS_NUM_THREADS=1",
        "",
        "| what | figure | baseline, same run | ratio | command |",
        "|---|---|---|---|---|",
    ]
    return "\n".join(head + lines) + "\n", ok


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats: checks the report, not the figures")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md", help="the page to write")
    ap.add_argument("--only", nargs="+", default=None, metavar="SCRIPT",
                    help="only these scripts (names without .py)")
    args = ap.parse_args()
    text, ok = report(args.quick, args.only)
    write_text(text, args.out)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

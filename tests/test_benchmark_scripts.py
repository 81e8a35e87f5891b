"""The diagnostic scripts of benchmarks/ answer bad input with one line and exit status 2."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_script(name: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / name), *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(("args", "field"), [
    (("--gap", "5"), "--gap"),
    (("--leader-energy", "0.2"), "--leader-energy"),
    (("--dt", "1", "0"), "--dt"),
    (("--points", "1"), "--points"),
])
def test_follower_slice_bad_input(args, field):
    done = run_script("follower_slice.py", *args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in done.stderr


@pytest.mark.parametrize(("args", "field"), [
    (("--sizes", "4"), "--sizes"),
    (("--sizes", "100000"), "--sizes"),
    (("--sizes", "80", "--dataset", "no/such.parquet"), "no/such.parquet"),
])
def test_learning_curve_bad_input(args, field):
    done = run_script("surrogate_learning_curve.py", *args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in done.stderr

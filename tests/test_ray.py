"""The Ray backend, for real: a small dataset build on a local Ray instance (2 CPUs, no
dashboard) gives the same rows as in-process and the process pool for the same seed.

Ray is an optional extra; CI installs it (Makefile: ``pip install -e '.[dev,ray]'``), so
there this test runs rather than skips.
"""

from __future__ import annotations

import numpy as np
import pytest
from lap_standin import StandinSolve, standin_lap_time

from lapmodel.surrogate.dataset import Design, make_tasks
from lapmodel.surrogate.store import build_dataset, read_rows
from racesim.parallel import RayExecutor, make_executor

ray = pytest.importorskip("ray")

META = {"physics_hash": "r" * 64, "build": {"seed": 5}}


def _rows(path):
    rows = read_rows(path)[0].drop_columns(["solve_time_s"]).to_pylist()
    return [{k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in r.items()} for r in rows]


def test_ray_build_matches_in_process_and_pool(tmp_path):
    tasks = make_tasks(Design(), standin_lap_time, 10, 4, 2, 5)
    solve = StandinSolve(fail_every=3)
    results = {}
    for name, kwargs in (("inproc", {"workers": 1}), ("pool", {"workers": 2}),
                         ("ray", {"workers": 2, "ray": True})):
        out = tmp_path / f"{name}.parquet"
        with make_executor(**kwargs) as ex:
            if name == "ray":
                assert isinstance(ex, RayExecutor) and ray.is_initialized()
                # the work really ran in Ray worker processes, not in this one
                pids = set(ex.map(_worker_pid, range(4)))
                assert pids and _worker_pid(0) not in pids
            build_dataset(out, tasks, solve, ex.as_completed, meta=META, chunk_size=5)
        results[name] = _rows(out)
    assert not ray.is_initialized()  # the executor shut down the instance it started
    assert results["inproc"] == results["pool"] == results["ray"]
    assert len(results["ray"]) == len(tasks)


def _worker_pid(_: int) -> int:
    import os

    return os.getpid()

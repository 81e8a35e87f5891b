"""The dataset machinery: design, resumable chunked build, failures kept, executors agree.

The solves here are the closed-form stand-in of tests/lap_standin.py; the real Nash solve
is exercised by the slow test at the end.
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from lap_standin import StandinSolve, standin_lap_time

from lapmodel.errors import ArtifactError, InputError
from lapmodel.surrogate.dataset import TEST_ID_OFFSET, Design, make_tasks
from lapmodel.surrogate.store import build_dataset, read_rows
from racesim.parallel import make_executor

META = {"physics_hash": "h" * 64, "build": {"seed": 3}}


def _tasks(n=24, n_test=8, n_rep=3, seed=3):
    return make_tasks(Design(), standin_lap_time, n, n_test, n_rep, seed)


def test_design_stays_in_its_domain_and_is_seeded():
    tasks = _tasks(200, 50, 0)
    d = Design()
    gaps = np.array([t.gap_s for t in tasks])
    el = np.array([t.leader_energy for t in tasks])
    ef = np.array([t.follower_energy for t in tasks])
    assert gaps.min() >= d.gap_s[0] and gaps.max() <= d.gap_s[1]
    assert el.min() >= d.leader_energy[0] and el.max() <= d.leader_energy[1]
    assert ef.min() >= d.follower_energy[0] - 1e-12 and ef.max() <= d.follower_energy[1] + 1e-12
    dt = standin_lap_time(ef) - standin_lap_time(el)
    assert dt.min() >= d.dt_free_s[0] - 1e-6 and dt.max() <= d.dt_free_s[1] + 1e-6
    assert tasks == _tasks(200, 50, 0)
    assert tasks != _tasks(200, 50, 0, seed=4)
    # more gaps close up than far away (gap_power > 1)
    assert np.mean(gaps < 1.0) > 0.5


def test_train_prefix_is_stable_and_test_is_independent():
    small = [t for t in _tasks(16, 4, 0) if t.split == "train"]
    big = [t for t in _tasks(32, 4, 0) if t.split == "train"]
    assert big[:16] == small
    test = [t for t in _tasks(16, 4, 0) if t.split == "test"]
    assert all(t.sample_id >= TEST_ID_OFFSET for t in test)
    assert {(t.gap_s, t.leader_energy) for t in test}.isdisjoint({(t.gap_s, t.leader_energy) for t in small})


def test_repeats_resolve_train_samples():
    tasks = _tasks(24, 8, 3)
    reps = [t for t in tasks if t.repeat > 0]
    assert len(reps) == 3 * 2
    base = {t.sample_id: t for t in tasks if t.repeat == 0}
    for r in reps:
        assert (r.gap_s, r.leader_energy, r.follower_energy) == (
            base[r.sample_id].gap_s, base[r.sample_id].leader_energy, base[r.sample_id].follower_energy)


def test_bad_counts_are_input_errors():
    with pytest.raises(InputError, match="--samples"):
        make_tasks(Design(), standin_lap_time, -1, 0, 0, 0)
    with pytest.raises(InputError, match="--repeats"):
        make_tasks(Design(), standin_lap_time, 2, 0, 3, 0)
    with pytest.raises(InputError, match="gap_s"):
        Design(gap_s=(1.0, 0.5))


def test_build_keeps_failures_and_sorts(tmp_path):
    out = tmp_path / "d.parquet"
    tasks = _tasks()
    report = build_dataset(out, tasks, StandinSolve(fail_every=5), map, meta=META, chunk_size=5)
    table, meta = read_rows(out, META["physics_hash"])
    assert report.total == len(tasks) == table.num_rows
    statuses = table["status"].to_pylist()
    n_fail = sum(1 for s in statuses if s != "solved")
    assert n_fail == report.failed > 0
    failed = [r for r in table.to_pylist() if r["status"] != "solved"]
    assert all(np.isnan(r["gap_after_s"]) for r in failed)
    keys = list(zip(table["sample_id"].to_pylist(), table["repeat"].to_pylist(), strict=True))
    assert keys == sorted(set(keys))
    assert meta["build"] == META["build"]
    assert not (tmp_path / "d.parquet.parts").exists()


class _Interrupt(Exception):
    pass


def test_interrupted_build_resumes_without_duplicates_or_gaps(tmp_path):
    out = tmp_path / "d.parquet"
    tasks = _tasks()
    solve = StandinSolve()
    calls = []

    def dying_map(fn, chunk):
        for t in chunk:
            if len(calls) == 13:
                raise _Interrupt
            calls.append(t)
            yield fn(t)

    with pytest.raises(_Interrupt):
        build_dataset(out, tasks, solve, dying_map, meta=META, chunk_size=4)
    assert not out.exists()  # nothing merged; only whole chunks on disk
    parts = sorted((tmp_path / "d.parquet.parts").glob("chunk_*.parquet"))
    assert len(parts) == 3 and sum(pq.read_metadata(p).num_rows for p in parts) == 12
    assert not list(tmp_path.glob("**/*.tmp"))
    with pytest.raises(ArtifactError, match="not merged yet.*--max-solves 0"):
        read_rows(out)
    again = []

    def counting_map(fn, chunk):
        for t in chunk:
            again.append(t)
            yield fn(t)

    report = build_dataset(out, tasks, solve, counting_map, meta=META, chunk_size=4)
    assert report.already_done == 12 and report.solved_now == len(tasks) - 12 == len(again)
    table, _ = read_rows(out)
    keys = list(zip(table["sample_id"].to_pylist(), table["repeat"].to_pylist(), strict=True))
    assert sorted(keys) == sorted({(t.sample_id, t.repeat) for t in tasks}) and len(keys) == len(set(keys))
    # a third run has nothing to do and changes nothing
    report = build_dataset(out, tasks, solve, counting_map, meta=META, chunk_size=4)
    assert report.solved_now == 0 and read_rows(out)[0].equals(table)
    # a build with more samples extends the same file
    more = _tasks(n=30)
    report = build_dataset(out, more, solve, map, meta=META, chunk_size=4)
    assert report.solved_now == len(more) - len(tasks)


def test_every_pending_solve_goes_to_one_map_whatever_the_chunk_size(tmp_path):
    # a map per chunk would leave workers idle whenever a chunk is smaller than the pool
    out = tmp_path / "d.parquet"
    tasks = _tasks(9, 0, 0)
    calls = []

    def recording_map(fn, items):
        items = list(items)
        calls.append(len(items))
        return map(fn, items)

    build_dataset(out, tasks, StandinSolve(), recording_map, meta=META, chunk_size=1)
    assert calls == [len(tasks)]
    assert read_rows(out)[0].num_rows == len(tasks)


def _without_timing(table):
    """Rows without the timing column, NaN as None so that equal rows compare equal."""
    rows = table.drop_columns(["solve_time_s"]).to_pylist()
    return [{k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in r.items()} for r in rows]


def test_in_process_and_process_pool_give_the_same_rows(tmp_path):
    tasks = _tasks(12, 4, 2)
    rows = []
    for i, (workers, how) in enumerate(((1, "map"), (2, "map"), (2, "as_completed"))):
        out = tmp_path / f"d{i}.parquet"
        with make_executor(workers) as ex:
            build_dataset(out, tasks, StandinSolve(fail_every=4), getattr(ex, how), meta=META, chunk_size=6)
        rows.append(_without_timing(read_rows(out)[0]))
    assert rows[0] == rows[1] == rows[2]


def test_resume_with_other_physics_is_refused(tmp_path):
    out = tmp_path / "d.parquet"
    build_dataset(out, _tasks(4, 0, 0), StandinSolve(), map, meta=META)
    other = {**META, "physics_hash": "x" * 64}
    with pytest.raises(ArtifactError, match="physics_hash"):
        build_dataset(out, _tasks(4, 0, 0), StandinSolve(), map, meta=other)
    with pytest.raises(ArtifactError, match="other physics"):
        read_rows(out, "x" * 64)


def test_unreadable_and_wrong_schema_files(tmp_path):
    bad = tmp_path / "bad.parquet"
    bad.write_text("not parquet")
    with pytest.raises(ArtifactError, match="bad.parquet"):
        read_rows(bad)
    import pyarrow as pa

    other = tmp_path / "other.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), other)
    with pytest.raises(ArtifactError, match="schema"):
        read_rows(other)
    with pytest.raises(ArtifactError, match="not found"):
        read_rows(tmp_path / "missing.parquet")


def test_retry_failed_replaces_failed_rows(tmp_path):
    out = tmp_path / "d.parquet"
    tasks = _tasks(10, 0, 0)
    build_dataset(out, tasks, StandinSolve(fail_every=3), map, meta=META)
    failed = sum(1 for s in read_rows(out)[0]["status"].to_pylist() if s != "solved")
    assert failed > 0
    report = build_dataset(out, tasks, StandinSolve(), map, meta=META, retry_failed=True)
    table = read_rows(out)[0]
    assert report.solved_now == failed and report.failed == 0 and table.num_rows == len(tasks)


def test_cli_build_dataset_runs_and_resumes(tmp_path, monkeypatch, capsys):
    import json

    from lap_standin import standin_frontier

    import lapmodel.frontier as frontier_module
    import lapmodel.surrogate.dataset as dataset_module
    from racesim.cli import main

    # the real solve and frontier are slow; the command's own logic is what is tested here
    monkeypatch.setattr(dataset_module, "NashSolve", lambda *a, **k: StandinSolve(fail_every=7))
    monkeypatch.setattr(frontier_module, "load_frontier", lambda *a, **k: standin_frontier())
    out = tmp_path / "d.parquet"
    args = ["lapmodel", "build-dataset", "--samples", "12", "--test-samples", "4", "--repeats", "1",
            "--out", str(out), "--ds", "20"]
    assert main(args) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert first["rows"] == 12 + 4 + 2 and first["solved_now"] == 18 and first["failed"] > 0
    table, meta = read_rows(out, dataset_module.dataset_physics_hash("zandvoort", "inmotion", 20.0))
    assert meta["build"]["ds"] == 20.0 and meta["build"]["design"]["gap_s"] == [0.15, 2.5]
    assert main(args) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert again["solved_now"] == 0 and again["already_done"] == 18


def test_cli_build_dataset_solves_one_split_first_and_then_the_rest(tmp_path, standin_build, capsys):
    import json

    from racesim.cli import main

    out, whole = tmp_path / "d.parquet", tmp_path / "whole.parquet"
    args = ["lapmodel", "build-dataset", "--samples", "12", "--test-samples", "4", "--repeats", "1", "--ds", "20"]
    assert main([*args, "--out", str(out), "--split", "test"]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert first["rows"] == first["solved_now"] == 4
    assert set(read_rows(out)[0]["split"].to_pylist()) == {"test"}
    assert main([*args, "--out", str(out)]) == 0
    rest = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rest["already_done"] == 4 and rest["solved_now"] == 14 and rest["rows"] == 18
    assert main([*args, "--out", str(whole)]) == 0  # the same rows as a build in one go
    assert read_rows(out)[0].drop(["solve_time_s"]).equals(read_rows(whole)[0].drop(["solve_time_s"]))


@pytest.fixture
def standin_build(monkeypatch):
    """build-dataset on stand-ins: the solve and the frontier."""
    from lap_standin import standin_frontier

    import lapmodel.frontier as frontier_module
    import lapmodel.surrogate.dataset as dataset_module

    monkeypatch.setattr(dataset_module, "NashSolve", lambda *a, **k: StandinSolve())
    monkeypatch.setattr(frontier_module, "load_frontier", lambda *a, **k: standin_frontier())


def test_cli_build_dataset_solves_the_repeats_alone(tmp_path, standin_build, capsys):
    import json

    import lapmodel.surrogate.dataset as dataset_module
    from racesim.cli import main

    out = tmp_path / "d.parquet"
    args = ["lapmodel", "build-dataset", "--samples", "12", "--test-samples", "4", "--repeats", "2", "--ds", "20",
            "--out", str(out)]
    assert main([*args, "--split", "repeats"]) == 0
    first = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    rows = read_rows(out)[0]
    assert first["solved_now"] == 2 * (len(dataset_module.START_OFFSETS_M) - 1) == rows.num_rows
    assert min(rows["repeat"].to_pylist()) >= 1 and set(rows["sample_id"].to_pylist()) == {0, 1}
    assert main(args) == 0  # the rest of the build; the repeats stay as they are
    rest = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rest["already_done"] == first["rows"] and rest["rows"] == 12 + 4 + first["rows"]


def test_max_solves_merges_what_is_done(tmp_path):
    out = tmp_path / "d.parquet"
    tasks = _tasks(10, 2, 0)
    report = build_dataset(out, tasks, StandinSolve(), map, meta=META, max_solves=5)
    assert report.solved_now == 5 and read_rows(out)[0].num_rows == 5
    report = build_dataset(out, tasks, StandinSolve(), map, meta=META, max_solves=0)
    assert report.solved_now == 0 and report.total == 5
    report = build_dataset(out, tasks, StandinSolve(), map, meta=META)
    assert report.solved_now == 7 and report.total == 12


def test_show_dataset_counts_statuses_and_plots(tmp_path, capsys):
    import json

    from racesim.cli import main

    out = tmp_path / "d.parquet"
    build_dataset(out, _tasks(12, 4, 1), StandinSolve(fail_every=4), map, meta=META)
    assert main(["lapmodel", "show-dataset", "--dataset", str(out), "--plot", str(tmp_path / "m.png")]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert sum(doc["statuses"].values()) == doc["rows"] == 18
    assert doc["statuses"]["error: Maximum_Iterations_Exceeded"] == 6  # ids 0, 4, 8, 1000000 and id 0 repeated twice
    assert (tmp_path / "m.png").stat().st_size > 5_000
    assert "order_change" not in doc


def test_show_dataset_counts_a_stackelberg_builds_order_changes(tmp_path, capsys):
    import json

    from lap_standin import StandinStackelberg

    from lapmodel.surrogate import store
    from racesim.cli import main

    out = tmp_path / "d.parquet"
    build_dataset(out, _tasks(12, 4, 1), StandinStackelberg(fail_every=4), map,
                  meta={**META, "build": {"method": "stackelberg"}})
    table, _ = read_rows(out)
    assert main(["lapmodel", "show-dataset", "--dataset", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    solved = [r for r in table.to_pylist() if r["status"] == "solved"]
    assert doc["order_change"] == sum(r["order_change"] for r in solved) and doc["rounds"] == {"median": 3.0, "max": 3}
    assert doc["solve_cpu_s"] == {"rows": 0, "total": 0.0, "mean": None, "wall_of_those_rows": 0.0}  # none measured
    assert doc["rows_without_delay_parts"] == 0
    old = table.drop(sorted(store.OPTIONAL_COLUMNS))   # as built before the delay parts were kept
    pq.write_table(store._with_meta(old, {**META, "build": {"method": "stackelberg"}}), out)
    assert main(["lapmodel", "show-dataset", "--dataset", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["rows_without_delay_parts"] == len(solved)


@pytest.mark.slow
def test_real_nash_solve_row_convention():
    """A real game, far enough apart to converge: the leader is car A, the follower car B."""
    from lapmodel.surrogate.dataset import NashSolve, Task

    row = NashSolve("zandvoort", "inmotion", 20.0)(Task(0, 0, "train", 1.5, 0.07, 0.04))
    assert row["status"] == "solved", row["message"]
    free_gap = 1.5 + row["free_lap_time_follower_s"] - row["free_lap_time_leader_s"]
    # the slower follower (4 %) drops back by its free-air deficit, ~19.5 s; no tow that far back
    assert row["gap_after_s"] == pytest.approx(free_gap, abs=0.02) and row["gap_after_s"] > 15.0
    assert row["gap_after_s"] == pytest.approx(1.5 + row["lap_time_follower_s"] - row["lap_time_leader_s"], abs=1e-6)
    assert row["energy_used_leader"] <= 0.07 + 1e-6 and row["energy_used_follower"] <= 0.04 + 1e-6


@pytest.mark.slow
def test_real_stackelberg_solve_row(tmp_path):
    """The gate's sample 1000007: 2.07 s apart the follower answers in free air, and the leader
    commits to its single-car lap; the row passes the build's checks."""
    import pyarrow as pa

    from lapmodel.surrogate.dataset import NashSolve, Task, dataset_physics_hash, schema_for
    from lapmodel.surrogate.store import check_rows_match_build

    task = Task(0, 0, "train", 2.0696125713181757, 0.08774917670707183, 0.0753980342287369)
    row = NashSolve("zandvoort", "inmotion", 20.0, "stackelberg")(task)
    assert row["status"] == "solved", row["message"]
    assert row["leader"] == "A" and row["order_change"] is False and row["commitment"] == "single-car"
    assert row["follower_regret_s"] <= 0.01 and row["leader_gain_best_s"] <= 0.01
    assert row["lap_time_leader_s"] == pytest.approx(row["free_lap_time_leader_s"], abs=0.05)
    assert row["lap_time_follower_s"] == pytest.approx(row["free_lap_time_follower_s"], abs=0.05)
    meta = {"physics_hash": dataset_physics_hash("zandvoort", "inmotion", 20.0, "stackelberg"),
            "build": {"track": "zandvoort", "vehicle": "inmotion", "ds": 20.0, "method": "stackelberg",
                      "design": {"gap_s": [0.15, 2.5], "leader_energy": [0.03, 0.09],
                                 "follower_energy": [0.03, 0.11]}}}
    check_rows_match_build(pa.Table.from_pylist([row], schema=schema_for("stackelberg")), meta, "row")


def test_a_stackelberg_build_keeps_its_game_columns(tmp_path):
    from lap_standin import StandinStackelberg

    from lapmodel.surrogate.dataset import GAME_COLUMNS, schema_for

    out = tmp_path / "s.parquet"
    meta = {"physics_hash": "h" * 64, "build": {"seed": 3, "method": "stackelberg"}}
    report = build_dataset(out, _tasks(10, 2, 0), StandinStackelberg(fail_every=4), map, meta=meta, chunk_size=3)
    assert report.total == 12 and report.failed > 0
    table, _ = read_rows(out, meta["physics_hash"])
    assert table.schema == schema_for("stackelberg")
    rows = table.to_pylist()
    solved = [r for r in rows if r["status"] == "solved"]
    failed = [r for r in rows if r["status"] != "solved"]
    assert all(r["leader"] == "A" and r["pool_size"] == 3 for r in solved)
    # a failure keeps its row, with its game fields empty
    assert all(r[name] is None or r[name] != r[name] for r in failed for name, _ in GAME_COLUMNS)
    # an edited game field breaks the digest like any other
    edited = table.set_column(table.schema.get_field_index("order_change"), "order_change",
                              pa.array([not v for v in table["order_change"].to_pylist()], pa.bool_()))
    pq.write_table(edited.replace_schema_metadata(pq.read_schema(out).metadata), out)
    with pytest.raises(ArtifactError, match="digest"):
        read_rows(out)


def test_a_stackelberg_file_from_before_the_cpu_column_reads_it_as_null_and_resumes(tmp_path):
    import dataclasses

    from lap_standin import StandinStackelberg

    from lapmodel.surrogate import store
    from lapmodel.surrogate.dataset import schema_for

    @dataclasses.dataclass(frozen=True)
    class Timed(StandinStackelberg):
        def __call__(self, task):
            return {**super().__call__(task), "solve_cpu_s": 2.5}

    out = tmp_path / "s.parquet"
    meta = {"physics_hash": "h" * 64, "build": {"seed": 3, "method": "stackelberg"}}
    tasks = _tasks(10, 2, 0)
    build_dataset(out, tasks, StandinStackelberg(), map, meta=meta, max_solves=4)
    old = read_rows(out)[0].drop(sorted(store.OPTIONAL_COLUMNS))  # as a file written before the columns existed
    pq.write_table(store._with_meta(old, meta), out)
    table, _ = read_rows(out)
    assert table.schema == schema_for("stackelberg") and table["solve_cpu_s"].null_count == 4
    assert table["leader_delay_s"].null_count == table["leader_plan_time_s"].null_count == 4
    build_dataset(out, tasks, Timed(), map, meta=meta)
    cpu = read_rows(out)[0]["solve_cpu_s"].to_pylist()
    assert len(cpu) == 12 and cpu.count(None) == 4 and cpu.count(2.5) == 8


def test_a_stackelberg_file_without_its_game_columns_is_refused(tmp_path):
    out = tmp_path / "s.parquet"
    build_dataset(out, _tasks(4, 0, 0), StandinSolve(), map, meta=META)   # ibr columns only
    schema = pq.read_schema(out)
    doc = json.loads(schema.metadata[b"racesim"])
    doc["build"] = {"seed": 3, "method": "stackelberg"}
    table = pq.read_table(out).replace_schema_metadata({b"racesim": json.dumps(doc).encode()})
    pq.write_table(table, out)
    with pytest.raises(ArtifactError, match="columns: missing leader"):
        read_rows(out)


def test_a_focus_box_takes_its_share_and_leaves_the_default_design_alone():
    import dataclasses

    def points(design):
        return np.array([[t.gap_s, t.leader_energy, t.follower_energy]
                         for t in make_tasks(design, standin_lap_time, 400, 200, 0, 3)])

    plain, none = points(Design()), points(Design(focus_share=0.0, focus_gap_s=(0.2, 0.5)))
    assert np.array_equal(plain, none)  # without a share the box changes nothing
    d = Design(focus_share=0.5)
    x = points(d)
    inside = ((x[:, 0] <= d.focus_gap_s[1]) & (x[:, 1] >= d.focus_leader_energy[0])
              & (x[:, 1] <= d.focus_leader_energy[1]))
    base = ((plain[:, 0] <= d.focus_gap_s[1]) & (plain[:, 1] >= d.focus_leader_energy[0])
            & (plain[:, 1] <= d.focus_leader_energy[1]))
    assert inside.mean() > base.mean() + 0.3   # half the samples drawn in the box (0.5 + 0.5 × base)
    assert np.all(x[:, 0] >= d.gap_s[0]) and np.all(x[:, 1] <= d.leader_energy[1])
    with pytest.raises(InputError, match="focus_gap_s"):
        dataclasses.replace(d, focus_gap_s=(0.1, 3.0))
    with pytest.raises(InputError, match="focus_share"):
        Design(focus_share=1.5)


def _stackelberg_row(**kw):
    """A solved Stackelberg row, A leading: the leader's plan 100 s, priced delay 2 s (0.5 s of
    it the overrun's: 2 x 250 s x 0.001), the follower passing by 1 s."""
    from lapmodel.nash.plans import ENERGY_PRICE, ENERGY_SLACK, FORCE_PRICE

    overrun, dtde, excess = 0.001 + ENERGY_SLACK, 250.0, 0.15
    delay = ENERGY_PRICE * dtde * 0.001 + FORCE_PRICE * excess
    row = {"sample_id": 1, "repeat": 0, "status": "solved", "leader": "A", "commitment": "single-car",
           "gap_s": 0.3, "leader_energy": 0.06, "energy_used_leader": 0.06 + overrun,
           "free_lap_time_leader_s": 100.0, "lap_time_leader_s": 100.0 + delay, "gap_after_s": -1.0,
           "order_change": True, "leader_plan_time_s": 100.0, "leader_delay_s": delay, "leader_overrun": overrun,
           "leader_excess_time_s": excess, "leader_dtde_s": dtde, "follower_delay_s": 0.0}
    return {**row, **kw}


def test_the_race_takes_a_committed_leader_on_its_physical_delay():
    from lapmodel.surrogate.dataset import race_row

    row = _stackelberg_row()
    out = race_row(row)
    physical = 250.0 * 0.001 + 0.5 * 0.15  # the overrun at the frontier's slope, half the excess time
    assert out["lap_time_leader_s"] == pytest.approx(100.0 + physical, abs=1e-12)
    earlier = row["leader_delay_s"] - physical
    assert out["gap_after_s"] == pytest.approx(-1.0 + earlier, abs=1e-12)   # t_B - t_A: A arrives earlier
    assert out["order_change"] == (out["gap_after_s"] < 0)
    flipped = race_row(_stackelberg_row(gap_after_s=-0.5))   # 1.675 s earlier: A stays ahead
    assert flipped["gap_after_s"] > 0 and flipped["order_change"] is False
    b_leads = race_row(_stackelberg_row(leader="B", gap_after_s=1.0))   # B ahead: its earlier arrival lowers t_B - t_A
    assert b_leads["gap_after_s"] == pytest.approx(1.0 - earlier, abs=1e-12)
    assert race_row(_stackelberg_row(leader_plan_time_s=None)) is None   # no parts: not raced
    failed = _stackelberg_row(status="unverified", leader_plan_time_s=None)
    assert race_row(failed) is failed
    plain = {"sample_id": 1, "status": "solved", "lap_time_leader_s": 101.0}
    assert race_row(plain) is plain   # a follower or Nash row as it is


def test_the_parts_of_a_single_car_commitment_follow_from_its_row():
    from lapmodel.surrogate.dataset import split_single_car_row, unsplit

    row = _stackelberg_row()
    old = {**row, **dict.fromkeys(("leader_plan_time_s", "leader_delay_s", "leader_overrun",
                                   "leader_excess_time_s", "leader_dtde_s", "follower_delay_s"))}
    got = split_single_car_row(old, lambda budget: 250.0)
    for k in ("leader_plan_time_s", "leader_delay_s", "leader_overrun", "leader_excess_time_s", "leader_dtde_s"):
        assert got[k] == pytest.approx(row[k], rel=1e-9, abs=1e-12), k
    assert got["follower_delay_s"] is None
    assert split_single_car_row(row, lambda budget: 250.0) is None          # has its parts
    robust = {**old, "commitment": "robust to 3 from the incumbent"}
    assert split_single_car_row(robust, lambda budget: 250.0) is None and unsplit(robust)
    assert not unsplit(old) and not unsplit(row) and not unsplit({**robust, "status": "unverified"})


def test_a_build_solves_again_the_rows_it_is_told_to_redo(tmp_path):
    out = tmp_path / "d.parquet"
    tasks = _tasks(6, 0, 0)
    build_dataset(out, tasks, StandinSolve(), map, meta=META)
    marked = {tasks[1].sample_id, tasks[4].sample_id}
    calls = []

    def solve(task):
        calls.append(task.sample_id)
        return {**StandinSolve()(task), "message": "again"}

    def redo(row):
        return row["sample_id"] in marked and row["message"] != "again"

    def cut_after_one(fn, todo):   # a build killed after its first solve: one chunk, no merge
        yield fn(todo[0])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        build_dataset(out, tasks, solve, cut_after_one, meta=META, chunk_size=1, redo=redo)
    assert len(calls) == 1
    report = build_dataset(out, tasks, solve, map, meta=META, redo=redo)   # the chunk's row is done
    assert sorted(calls) == sorted(marked) and report.solved_now == 1
    table, _ = read_rows(out)
    assert table.num_rows == 6
    assert {r["sample_id"] for r in table.to_pylist() if r["message"] == "again"} == marked
    assert build_dataset(out, tasks, solve, map, meta=META, redo=redo).solved_now == 0


def test_a_build_gains_an_extension_of_its_band_that_is_solved_first_and_then_fixed(tmp_path, standin_build, capsys):
    from lap_standin import standin_frontier

    from lapmodel.surrogate.dataset import EXTENSION_ID_OFFSET, build_domain
    from racesim.cli import main

    out = tmp_path / "d.parquet"
    args = ["lapmodel", "build-dataset", "--samples", "8", "--test-samples", "4", "--repeats", "1", "--ds", "20",
            "--out", str(out)]
    assert main([*args, "--max-solves", "5"]) == 0
    before = read_rows(out)[0]
    ext = ["--extend-dt-band", "3,5", "--extend-samples", "6", "--extend-test-samples", "3"]
    assert main([*args, *ext, "--max-solves", "9"]) == 0
    capsys.readouterr()
    table, meta = read_rows(out)
    ids = np.asarray(table["sample_id"].to_pylist())
    new = ids[ids >= EXTENSION_ID_OFFSET]
    assert len(new) == 9 and (ids < EXTENSION_ID_OFFSET).sum() == 5  # the extension's solves went first
    assert sorted(table.filter(pa.compute.greater_equal(table["sample_id"], EXTENSION_ID_OFFSET))["split"]
                  .to_pylist()) == ["test"] * 3 + ["train"] * 6
    assert table.filter(pa.compute.less(table["sample_id"], EXTENSION_ID_OFFSET)).equals(before)
    lap_time = standin_frontier().lap_times_at
    rows = table.to_pydict()
    dt = [lap_time(np.array([f]))[0] - lap_time(np.array([e]))[0]
          for i, e, f in zip(rows["sample_id"], rows["leader_energy"], rows["follower_energy"], strict=True)
          if i >= EXTENSION_ID_OFFSET]
    assert min(dt) >= 3 - 1e-6 and max(dt) <= 5 + 1e-6
    assert meta["build"]["extension"]["samples"] == 6
    assert build_domain(meta["build"])["dt_free_s"] == (-4.0, 5.0)
    assert main([*args, *ext]) == 0  # the rest of both designs
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["rows"] == 8 + 4 + 2 + 6 + 3
    # the surrogate's domain spans both bands, and validate reports the added band's test rows apart
    stem = tmp_path / "w"
    assert main(["lapmodel", "train-surrogate", "--dataset", str(out), "--out", str(stem), "--epochs", "20",
                 "--hidden", "8", "--json"]) == 0
    capsys.readouterr()
    assert json.loads(stem.with_suffix(".json").read_text())["dt_free_s"] == [-4.0, 5.0]
    assert main(["lapmodel", "validate", "--dataset", str(out), "--weights", str(stem), "--json"]) == 0
    v = json.loads(capsys.readouterr().out)
    assert v["n_test"] == 4 + 3 and v["extension"]["n_test"] == 3
    assert main(["lapmodel", "show-dataset", "--dataset", str(out)]) == 0
    assert json.loads(capsys.readouterr().out)["extension_by_split"] == {"test/solved": 3, "train/solved": 6}
    other = ["--extend-dt-band", "3,6", "--extend-samples", "6"]
    assert main([*args, *other]) == 2  # an extension does not change once there
    assert "build: differs" in capsys.readouterr().err
    assert main([*args, "--extend-samples", "4"]) == 2
    assert "--extend-dt-band" in capsys.readouterr().err
    assert main([*args, "--extend-dt-band=-1,2", "--extend-samples", "4"]) == 2
    assert "inside the design's band" in capsys.readouterr().err

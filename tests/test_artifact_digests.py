"""Every artifact carries a digest of its own content, recomputed on load: a file changed
after it was written is refused by name (one line, exit 2 on the command line)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from lap_standin import StandinSolve, standin_lap_time
from racesim_fixtures import synthetic_frontier

import lapmodel.frontier as frontier_mod
from lapmodel.digest import stamp
from lapmodel.errors import ArtifactError
from lapmodel.frontier import frontier_from_json, frontier_to_json, load_frontier
from lapmodel.surrogate.dataset import Design, dataset_physics_hash, make_tasks
from lapmodel.surrogate.model import load_surrogate
from lapmodel.surrogate.store import build_dataset, check_rows_match_build, read_rows
from lapmodel.transition import NashLapModel
from racesim.cli import main
from strategies.ppo.policy import load_policy

ROOT = Path(__file__).resolve().parents[1]


def test_every_shipped_artifact_passes_its_own_digest():
    load_frontier()  # the shipped frontier is used only when its digest holds
    frontier_from_json((ROOT / "lapmodel/data/frontiers/zandvoort_inmotion_ds10.json").read_text(), "shipped")
    load_surrogate()
    read_rows(ROOT / "lapmodel/data/datasets/zandvoort_inmotion_follower.parquet")
    for sidecar in (ROOT / "strategies/ppo/data").glob("*.json"):
        load_policy(sidecar.with_suffix(""))


def _cache(tmp_path, monkeypatch) -> Path:
    """The shipped frontier copied into an empty cache under the name load_frontier reads."""
    from lapmodel.ocp_config import OCPConfig
    from lapmodel.physics import physics_hash
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    monkeypatch.setattr(frontier_mod, "resources", _NoShipped())
    tr, vp = load_track("zandvoort", 10.0), load_vehicle("inmotion")
    want = physics_hash(tr, vp, tr.ds, extra={"ocp": OCPConfig()})
    path = tmp_path / f"frontier_zandvoort_inmotion_ds10_{want[:16]}_v2.json"
    path.write_text((ROOT / "lapmodel/data/frontiers/zandvoort_inmotion_ds10.json").read_text())
    return path


class _NoShipped:
    """importlib.resources without the shipped frontier: load_frontier goes to the cache."""

    def files(self, package):
        return Path("/nonexistent")


def test_a_hand_edited_frontier_cache_is_never_raced_but_computed_again(tmp_path, monkeypatch, capsys):
    path = _cache(tmp_path, monkeypatch)
    clean = load_frontier(cache=tmp_path)
    assert clean.pit_loss_s > 0  # the copy as written is used
    computed = []
    monkeypatch.setattr(frontier_mod, "compute_frontier", lambda *a, **k: computed.append(1) or clean)
    doc = json.loads(path.read_text())
    doc["lap_times_s"][3], doc["pit_loss_s"] = 1.0, -5.0
    for edited, problem in ((doc, "content_sha256: the content does not match"),
                            (stamp(doc), "lap_times_s")):  # a forged digest still meets the numbers' checks
        path.write_text(json.dumps(edited))
        capsys.readouterr()
        assert load_frontier(cache=tmp_path) == clean
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and problem in err and str(path) in err
    path.write_text(json.dumps(doc))
    monkeypatch.setenv("RACESIM_CACHE_DIR", str(tmp_path))
    assert main(["run", str(ROOT / "scenarios/four-cars.toml"), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(path) in err and "computing it again" in err
    assert len(computed) == 3


def test_a_frontier_with_a_negative_pit_loss_is_refused():
    doc = json.loads(frontier_to_json(synthetic_frontier()))
    doc["pit_loss_s"] = -1.0
    with pytest.raises(ArtifactError, match="pit_loss_s"):
        frontier_from_json(json.dumps(stamp(doc)), "f.json")


def test_a_hand_edited_surrogate_scaler_is_refused(tmp_path):
    src = ROOT / "lapmodel/data/surrogate/zandvoort_inmotion_follower"
    doc = json.loads(src.with_suffix(".json").read_text())
    (tmp_path / "s.safetensors").write_bytes(src.with_suffix(".safetensors").read_bytes())
    doc["y_std"][0] *= 100.0
    (tmp_path / "s.json").write_text(json.dumps(doc))
    with pytest.raises(ArtifactError, match="s.json: content_sha256"):
        load_surrogate(tmp_path / "s")
    doc["y_std"][0] = math.nan
    (tmp_path / "s.json").write_text(json.dumps(stamp(doc)))
    with pytest.raises(ArtifactError, match="y_std: must be finite"):
        load_surrogate(tmp_path / "s")


def test_surrogate_weights_swapped_under_their_sidecar_are_refused(tmp_path):
    from safetensors.numpy import load_file, save_file

    src = ROOT / "lapmodel/data/surrogate/zandvoort_inmotion_follower"
    (tmp_path / "s.json").write_text(src.with_suffix(".json").read_text())
    tensors = load_file(str(src.with_suffix(".safetensors")))
    tensors["layer0.bias"] = tensors["layer0.bias"] + 1e-3
    save_file(tensors, str(tmp_path / "s.safetensors"))
    with pytest.raises(ArtifactError, match="weights_sha256"):
        load_surrogate(tmp_path / "s")


def test_a_policy_sidecar_edited_or_with_a_non_finite_codec_is_refused(tmp_path):
    src = ROOT / "strategies/ppo/data/free-air-zandvoort"
    (tmp_path / "p.safetensors").write_bytes(src.with_suffix(".safetensors").read_bytes())
    doc = json.loads(src.with_suffix(".json").read_text())
    doc["codec"]["gap_log_s"] = 3.0
    (tmp_path / "p.json").write_text(json.dumps(doc))
    with pytest.raises(ArtifactError, match="content_sha256"):
        load_policy(tmp_path / "p")
    for value in (math.inf, math.nan):
        doc["codec"]["gap_log_s"] = value
        (tmp_path / "p.json").write_text(json.dumps(stamp(doc)))
        with pytest.raises(ArtifactError, match="codec: gap_log_s: must be finite"):
            load_policy(tmp_path / "p")


def _dataset(tmp_path, **build) -> Path:
    design = {k: list(v) if isinstance(v, tuple) else v for k, v in Design().__dict__.items()}
    full = {"design": design, "track": "zandvoort", "vehicle": "inmotion", "ds": 20.0, "method": "ibr", **build}
    meta = {"physics_hash": dataset_physics_hash("zandvoort", "inmotion", 20.0, "ibr"), "build": full}
    out = tmp_path / "d.parquet"
    build_dataset(out, make_tasks(Design(), standin_lap_time, 12, 4, 0, 0), StandinSolve(), map, meta=meta)
    return out


def test_a_dataset_whose_rows_were_edited_is_refused(tmp_path):
    out = _dataset(tmp_path)
    table = pq.read_table(out)
    gaps = table["gap_s"].to_pylist()
    gaps[0] += 0.1
    edited = table.set_column(table.schema.get_field_index("gap_s"), "gap_s", pa.array(gaps))
    pq.write_table(edited.replace_schema_metadata(table.schema.metadata), out)
    with pytest.raises(ArtifactError, match="content_sha256"):
        read_rows(out)


@pytest.mark.parametrize("build,field", [({"ds": 10.0}, "physics_hash"), ({"method": "follower"}, "physics_hash"),
                                         ({"design": {"gap_s": [0.5, 1.0], "leader_energy": [0.03, 0.09],
                                                      "follower_energy": [0.03, 0.11]}}, "gap_s")])
def test_train_surrogate_and_validate_refuse_rows_that_are_not_what_the_metadata_says(
        tmp_path, capsys, build, field):
    out = _dataset(tmp_path, **build)
    table, meta = read_rows(out)
    with pytest.raises(ArtifactError, match=field):
        check_rows_match_build(table, meta, str(out))
    assert main(["lapmodel", "train-surrogate", "--dataset", str(out), "--out", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err
    assert not (tmp_path / "w.json").exists()
    assert main(["lapmodel", "validate", "--dataset", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and field in err and str(out) in err


def test_a_damaged_exact_lap_cache_entry_is_solved_again(tmp_path, capsys):
    calls = []

    def solve(task):
        calls.append(task)
        return {"status": "solved", "lap_time_leader_s": 100.0, "lap_time_follower_s": 100.2,
                "free_lap_time_leader_s": 100.1, "free_lap_time_follower_s": 100.1,
                "energy_used_leader": 0.05, "energy_used_follower": 0.05,
                "free_energy_used_leader": 0.05, "free_energy_used_follower": 0.05}

    model = NashLapModel(synthetic_frontier(), solve, tmp_path)
    first = model.lap(0.5, 0.06, 0.06)
    again = model.lap(0.5, 0.06, 0.06)
    assert len(calls) == 1 and again == first  # served from the cache, digest verified
    (entry,) = tmp_path.glob("lap_*.json")
    doc = json.loads(entry.read_text())
    edited = json.dumps({**doc, "lap_time_follower_s": 1.0})
    damages = {"content_sha256": edited, "cannot read it": entry.read_text()[:40],
               "no digest": json.dumps({k: v for k, v in doc.items() if k != "content_sha256"})}
    capsys.readouterr()
    for n, (why, text) in enumerate(damages.items(), start=2):
        entry.write_text(text)
        healed = model.lap(0.5, 0.06, 0.06)
        err = capsys.readouterr().err
        assert healed == first and len(calls) == n  # an edited entry is never raced: solved again
        assert err.count("\n") == 1 and why in err and str(entry) in err and "discarded" in err
        assert json.loads(entry.read_text()) == doc  # and the entry is whole again
    assert np.isfinite(first.gap_after)

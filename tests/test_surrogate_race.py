"""Race level: the 10-lap comparison race run with the exact lap model and with the surrogate.

Slow (every interacting lap of the "nash" run is a Nash solve, minutes each; results are
cached on disk, so a second run is quick). A lap whose game does not solve takes the
surrogate's lap, flagged and counted, and the test reports how many did.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from racesim.lap_models import make_lap_model
from racesim.race import prepare, run_race
from racesim.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "nash-vs-surrogate-10.toml"


def _finish_gap(log) -> float:
    s = log.summary()
    times = {c["name"]: c["race_time_s"] for c in s["cars"]}
    return times["B"] - times["A"]


def _with_model(setup, model):
    return dataclasses.replace(setup, info=dataclasses.replace(setup.info, lap_model=model))


@pytest.mark.slow
def test_nash_and_surrogate_races_finish_within_0_3_s():
    from lapmodel.errors import ArtifactError

    sc = load_scenario(SCENARIO)
    try:
        sur_setup = prepare(sc)
    except ArtifactError as exc:  # not reached yet: see docs/surrogate.md, "Status here"
        pytest.skip(f"no usable shipped surrogate: {exc}")
    nash_sc = dataclasses.replace(sc, race=dataclasses.replace(sc.race, lap_model="nash"))
    nash = make_lap_model(nash_sc, sur_setup.info.frontier, nash_fallback=True)
    sur_log = run_race(sur_setup)
    nash_log = run_race(_with_model(sur_setup, nash))
    interacting = sum(1 for v in nash_log.laps["interacting"] if v)
    print(f"nash: {nash.solves} solves, {nash.hits} cache hits, {nash.failures} failed laps; "
          f"{interacting} interacting car-laps; finish gap nash {_finish_gap(nash_log):.3f} s, "
          f"surrogate {_finish_gap(sur_log):.3f} s")
    assert interacting >= 8
    assert abs(_finish_gap(nash_log) - _finish_gap(sur_log)) <= 0.3

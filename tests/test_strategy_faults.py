"""A strategy that raises anything, ``SystemExit`` and ``KeyboardInterrupt`` included, retires
its car; a real Ctrl-C (the signal) still stops the race; a broken plug-in is one line, exit 2."""

from __future__ import annotations

import os
import signal
from importlib.metadata import EntryPoint

import pytest
from racesim_fixtures import Constant, fixed_reference, scenario_dict, setup_for

import strategies.registry as registry
from lapmodel.errors import InputError
from lapmodel.interrupts import stop_on_signals
from racesim.race import Race


class Throwing(Constant):
    """Raises ``exc`` on lap 2."""

    name = "throwing-test"

    def __init__(self, exc: BaseException) -> None:
        super().__init__()
        self.exc = exc

    def decide(self, obs):
        if obs.lap == 2:
            raise self.exc
        return super().decide(obs)


@pytest.mark.parametrize("exc", [SystemExit(0), SystemExit(3), KeyboardInterrupt(), MemoryError("big"),
                                 RecursionError("deep")])
def test_any_exception_of_a_strategy_retires_its_car_with_the_reason(exc):
    log = Race(setup_for(scenario_dict(laps=5), fixed_reference()), [Throwing(exc), Constant()]).run()
    by = {c["name"]: c for c in log.cars}
    assert by["C0"]["status"] == "retired" and type(exc).__name__ in by["C0"]["reason"]
    assert by["C0"]["laps"] == 2
    assert by["C1"]["status"] == "finished"


class SignalsItself(Constant):
    """Sends this process SIGINT on lap 2, as a user's Ctrl-C would arrive mid-decision."""

    def decide(self, obs):
        if obs.lap == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return super().decide(obs)


def test_the_users_ctrl_c_still_stops_the_race():
    setup = setup_for(scenario_dict(laps=5), fixed_reference())
    with stop_on_signals(), pytest.raises(KeyboardInterrupt):
        Race(setup, [SignalsItself(), Constant()]).run()


def _broken(monkeypatch, value: str) -> None:
    ep = EntryPoint("broken", value, registry.ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "entry_points", lambda group: [ep] if group == registry.ENTRY_POINT_GROUP else [])


@pytest.mark.parametrize("value", ["no_such_module_xyz:Strategy", "os:no_such_attribute",
                                   "sys:exit"])
def test_an_entry_point_that_cannot_be_imported_or_built_is_an_input_error(monkeypatch, value):
    _broken(monkeypatch, value)
    with pytest.raises(InputError, match="strategy 'broken': entry point"):
        registry.make_strategy("broken")


class FailsToStart(Constant):
    def reset(self, car, race, rng) -> None:
        raise SystemExit(1)


def test_a_strategy_that_cannot_start_is_an_input_error_naming_its_car():
    with pytest.raises(InputError, match="car 'C0': strategy 'constant-test' cannot start: SystemExit"):
        Race(setup_for(scenario_dict(laps=5), fixed_reference()), [FailsToStart(), Constant()])

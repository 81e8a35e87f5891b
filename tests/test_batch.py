"""Races side by side (racesim.batch): the same logs as alone, whatever the batch; faults
retire cars one by one; strategies without decide_batch run as they are; SimPy's behaviour
that the decision requests rely on."""

from __future__ import annotations

import gc
from pathlib import Path

import numpy as np
import pytest
import simpy
from racesim_fixtures import Constant, fixed_reference, scenario_dict, setup_for

import racesim.batch as batch
from racesim.batch import DecisionRequest, run_races
from racesim.race import Race, make_strategies
from racesim.scenario import load_scenario
from racesim.setup_cache import prepare_cached
from strategies.base import BatchStrategy, Decision
from strategies.ppo.policy import load_policy
from strategies.registry import make_strategy

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
POLICY = "ppo:strategies/ppo/data/surrogate-zandvoort"


def _same(a, b) -> None:
    assert a.laps == b.laps
    assert a.events == b.events
    assert a.results == b.results


def test_policy_rows_do_not_depend_on_the_batch():
    """Every batch size 1-300: each row's actions are the row's alone, bit for bit."""
    actor = load_policy("strategies/ppo/data/surrogate-zandvoort").actor
    rng = np.random.default_rng(3)
    x = rng.uniform(-1.0, 1.0, (300, actor.trunk[0][0].shape[1]))
    alone = np.vstack([actor.mean_rows(x[i:i + 1]) for i in range(300)])
    for n in range(1, 301):
        start = int(rng.integers(0, 301 - n))
        assert np.array_equal(actor.mean_rows(x[start:start + n]), alone[start:start + n]), n
    np.testing.assert_allclose(alone, actor.mean(x), rtol=0, atol=1e-12)  # the plain pass, to rounding


@pytest.mark.parametrize("path", sorted(p.name for p in SCENARIOS.glob("*.toml")
                                        if p.name not in ("nash-vs-surrogate-10.toml", "train.toml")))  # exact solves: slow; training settings
def test_a_scenario_gives_the_same_races_alone_and_in_a_batch(path):
    scenario = load_scenario(SCENARIOS / path)
    setup = prepare_cached(scenario)
    seats = [lambda: make_strategies(scenario)]
    policy = load_policy(POLICY[4:])
    if (scenario.state is None and setup.info.frontier.physics_hash == policy.physics_hash
            and policy.codec.matches(setup.info) is None):
        # batched in every seat, where the policy was trained (it refuses other physics and races)
        seats.append(lambda: [make_strategy(POLICY) for _ in scenario.cars])
    jobs = [(setup, make(), seed) for make in seats for seed in (1, 2, 3)]
    alone = [Race(setup, make(), seed).run() for make in seats for seed in (1, 2, 3)]
    for a, b in zip(alone, run_races(jobs), strict=True):
        _same(a, b)


@pytest.mark.parametrize("size", [1, 2, 7, 40])
def test_a_race_is_the_same_in_batches_of_any_size(size):
    setup = prepare_cached(load_scenario(SCENARIOS / "zandvoort-45.toml"))
    seeds = list(range(size))
    logs = run_races([(setup, [make_strategy(POLICY), make_strategy(POLICY)], s) for s in seeds])
    for s in (0, size - 1):
        _same(logs[s], Race(setup, [make_strategy(POLICY), make_strategy(POLICY)], s).run())


def test_a_race_without_lap_rows_is_the_same_race():
    setup = prepare_cached(load_scenario(SCENARIOS / "four-cars.toml"))
    for seats in (lambda: make_strategies(setup.scenario), lambda: [make_strategy(POLICY) for _ in range(4)]):
        full = run_races([(setup, seats(), s) for s in (1, 2)])
        bare = run_races([(setup, seats(), s) for s in (1, 2)], lap_rows=False)
        for a, b in zip(full, bare, strict=True):
            assert a.lap_rows and not b.lap_rows
            assert a.events == b.events and a.results == b.results


class Batched(Constant):
    """A constant strategy that decides in batches; counts its calls."""

    name = "batched-test"
    calls: list[int] = []

    def batch_key(self):
        return "batched-test"

    def decide_batch(self, observations):
        Batched.calls.append(len(observations))
        return [self.decide(o) for o in observations]


class RaisingBatch(Batched):
    """Its batch raises from lap 2 on."""

    def decide_batch(self, observations):
        if any(o.lap == 2 for o in observations):
            raise ValueError("batch broke")
        return super().decide_batch(observations)


class ShortBatch(Batched):
    def decide_batch(self, observations):
        return super().decide_batch(observations)[:-1]


def _setup():
    return setup_for(scenario_dict(laps=5), fixed_reference())


def test_batched_strategies_are_asked_together():
    setup = _setup()
    Batched.calls = []
    assert isinstance(Batched(), BatchStrategy)
    logs = run_races([(setup, [Batched(), Batched()], s) for s in range(6)])
    alone = [Race(setup, [Batched(), Batched()], s).run() for s in range(6)]
    for a, b in zip(alone, logs, strict=True):
        _same(a, b)
    assert max(Batched.calls) > 1  # several races' lap starts in one call


@pytest.mark.parametrize("kind", [RaisingBatch, ShortBatch])
def test_a_batch_that_fails_retires_each_of_its_cars_and_the_races_go_on(kind):
    setup = _setup()
    logs = run_races([(setup, [kind(), Constant()], s) for s in range(4)])
    for log in logs:
        by = {c["name"]: c for c in log.cars}
        assert by["C0"]["status"] == "retired"
        assert ("ValueError" in by["C0"]["reason"]) and ("strategy raised" in by["C0"]["reason"])
        assert by["C1"]["status"] == "finished"
    assert {c["name"]: c for c in logs[0].cars}["C0"]["laps"] == (2 if kind is RaisingBatch else 0)


def test_strategies_without_decide_batch_race_as_alone():
    setup = _setup()
    mixed = [[Constant(), Batched()], [Batched(), Constant()], [Constant(), Constant()]]
    logs = run_races([(setup, seats, 7) for seats in mixed])
    for seats, log in zip([[Constant(), Batched()], [Batched(), Constant()], [Constant(), Constant()]], logs,
                          strict=True):
        _same(log, Race(setup, seats, 7).run())


def test_the_users_interrupt_stops_the_batch(monkeypatch):
    class Interrupted(Batched):
        def decide_batch(self, observations):
            raise KeyboardInterrupt

    monkeypatch.setattr(batch, "user_interrupted", lambda: True)
    before = gc.get_threshold()
    with pytest.raises(KeyboardInterrupt):
        run_races([(_setup(), [Interrupted(), Constant()], 1)])
    assert gc.get_threshold() == before  # the collector's settings are the process's again


def test_races_run_with_the_collector_less_often_and_leave_its_settings_as_they_were(monkeypatch):
    seen = []

    class Watching(Batched):
        def decide_batch(self, observations):
            seen.append(gc.get_threshold()[0])
            return super().decide_batch(observations)

    before = gc.get_threshold()
    run_races([(_setup(), [Watching(), Constant()], 1)])
    assert seen and set(seen) == {max(before[0], batch.GC_YOUNG_THRESHOLD)} and gc.get_threshold() == before


def test_simpy_runs_an_answer_before_the_same_instants_urgent_events():
    """DecisionRequest sets SimPy's private ``_ok``/``_value`` (SimPy has no public way to
    trigger an event at a chosen priority): its public ``ok``/``value`` read them back, and
    the answer runs before a process started at the same instant (SimPy's URGENT)."""
    env = simpy.Environment()
    order: list[object] = []
    requests: list[DecisionRequest] = []

    def car():
        requests.append(DecisionRequest(env, "car", None))  # type: ignore[arg-type]
        d = yield requests[-1]
        order.append(("car", d.energy))

    def other():
        order.append("other")
        yield env.timeout(0)

    env.process(car())
    while not requests:
        env.step()
    env.process(other())  # its start is URGENT, at this instant
    requests[0].answer(Decision(energy=0.05))
    assert requests[0].triggered and requests[0].ok and requests[0].value == Decision(energy=0.05)
    env.run()
    assert order == [("car", 0.05), "other"]


def test_a_refused_request_raises_in_the_waiting_process_only():
    env = simpy.Environment()
    caught: list[str] = []
    request = DecisionRequest(env, None, None)  # type: ignore[arg-type]

    def car():
        try:
            yield request
        except ValueError as exc:
            caught.append(str(exc))

    env.process(car())
    env.step()  # the car starts and waits
    request.refuse(ValueError("no"))
    assert request.triggered and not request.ok
    env.run()  # the car took the exception: the environment does not crash
    assert caught == ["no"]

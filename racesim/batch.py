"""Many races side by side through the one race loop, their decisions asked for in batches.

Each race is its own :class:`racesim.race.Race` (its own SimPy environment, seed and log);
nothing of the race is written again here. A car whose strategy can decide in batches
(:class:`strategies.base.BatchStrategy`: a ``batch_key`` and ``decide_batch``) gets a
:class:`QueuedStrategy` in its seat: at its lap start ``decide`` returns an untriggered
:class:`DecisionRequest` and the car waits, exactly as a car driven by an RL agent does
(racesim.rl.env). :func:`run_races` steps every race until each one waits on a request or
has finished, then answers all open requests with one ``decide_batch`` call per key (one
per loaded policy), and goes on. Other strategies decide in the race itself, row by row.

The answer is scheduled ahead of everything else at its instant, so a race goes on as if
``decide`` had returned at once; with a policy whose rows do not depend on the batch
(:meth:`strategies.ppo.policy.NumpyActor.mean_rows`), a race gives the same log alone or in
a batch of any size (tests/test_batch.py).

Faults: a ``decide_batch`` that raises (or returns the wrong number of decisions) fails every
request of its call, so each of those cars retires with the strategy's exception as its
reason and its race goes on, as a car whose ``decide`` raises does. The user's Ctrl-C is not
a strategy's fault: it propagates and stops the command.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Hashable, Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np
import simpy

from lapmodel.interrupts import user_interrupted
from strategies.base import CarInfo, Decision, Observation, RaceInfo, Strategy

if TYPE_CHECKING:
    from racesim.log import RaceLog
    from racesim.race import Race, RaceSetup

GC_YOUNG_THRESHOLD = 10_000
"""Allocations between the cyclic collector's young-generation passes while races run side
by side (CPython's default is 700). A batch keeps hundreds of races' events, laps and
requests alive at once, and at the default the collector's passes over them cost about a
tenth of the batch's time; the races themselves leave few cycles (about 8 objects a race)."""

_NEVER = float("inf")  # SimPy's peek() when no event is left

FIRST = simpy.events.EventPriority(-1)
"""Priority of an answer: before SimPy's URGENT (0) events at the same instant."""


class DecisionRequest(simpy.Event):
    """An open lap start: triggered by :meth:`answer` with the Decision, or by :meth:`refuse`.

    SimPy triggers an event at a chosen priority only from inside (its own ``Timeout`` and
    ``Initialize`` set ``_ok`` and ``_value`` and schedule themselves); ``succeed()`` and
    ``fail()`` take no priority, and at SimPy's NORMAL priority other events of the same
    instant would run first and the race would differ from one whose ``decide`` returned
    at once. So these two methods do the same as SimPy's own events, and
    tests/test_batch.py pins the SimPy behaviour they rely on.
    """

    def __init__(self, env: simpy.Environment, owner: object, obs: Observation) -> None:
        super().__init__(env)
        self.owner, self.obs = owner, obs

    def answer(self, decision: Decision) -> None:
        """Give the car its decision, ahead of every other event at this instant."""
        self._ok = True
        self._value = decision
        self.env.schedule(self, priority=FIRST)

    def refuse(self, exc: BaseException) -> None:
        """Raise ``exc`` in the waiting car (it retires with it as the reason), first at this instant."""
        self._ok = False
        self._value = exc
        self.env.schedule(self, priority=FIRST)


def batch_key(strategy: object) -> Hashable | None:
    """The key under which ``strategy`` is decided together with others, or None (row by row)."""
    key_of = getattr(strategy, "batch_key", None)
    if key_of is None or not callable(getattr(strategy, "decide_batch", None)):
        return None
    key = key_of()
    return None if key is None else (type(strategy).__qualname__, type(strategy).__module__, key)


class QueuedStrategy:
    """The seat of a batched strategy in one race: ``decide`` opens a request in ``inbox``.

    ``reset`` and ``name`` are the strategy's own, so the race and its results see it.
    """

    def __init__(self, strategy: Strategy, key: Hashable, inbox: list[DecisionRequest]) -> None:
        self.strategy, self.key, self._inbox = strategy, key, inbox
        self.name = getattr(strategy, "name", type(strategy).__name__)
        self.env: simpy.Environment | None = None

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """The strategy's own reset."""
        self.strategy.reset(car, race, rng)

    def decide(self, obs: Observation) -> DecisionRequest:
        """Open a request; the race waits for its answer."""
        if self.env is None:
            raise RuntimeError(f"{self.name}: decide() before the batch attached its race")
        request = DecisionRequest(self.env, self, obs)
        self._inbox.append(request)
        return request


def run_races(jobs: Sequence[tuple[RaceSetup, Sequence[Strategy], int | None]],
              lap_rows: bool = True) -> list[RaceLog]:
    """Run the races ``(setup, strategies, seed)`` side by side; their logs, in order.

    Each race is :class:`racesim.race.Race` with these strategies and seed; the logs are
    those of ``Race(setup, strategies, seed, lap_rows).run()`` (see the module docstring).
    """
    with _fewer_collections():
        return _run_races(jobs, lap_rows)


@contextlib.contextmanager
def _fewer_collections() -> Iterator[None]:
    """Within the block the cyclic collector runs less often (:data:`GC_YOUNG_THRESHOLD`); the
    previous thresholds are restored on exit."""
    before = gc.get_threshold()
    gc.set_threshold(max(before[0], GC_YOUNG_THRESHOLD), *before[1:])
    try:
        yield
    finally:
        gc.set_threshold(*before)


def _run_races(jobs: Sequence[tuple[RaceSetup, Sequence[Strategy], int | None]], lap_rows: bool) -> list[RaceLog]:
    from racesim.race import Race

    inboxes: dict[int, list[DecisionRequest]] = {}
    races: dict[int, Race] = {}
    logs: list[RaceLog | None] = [None] * len(jobs)
    for i, (setup, strategies, seed) in enumerate(jobs):
        inbox: list[DecisionRequest] = []
        seats: list[Strategy | QueuedStrategy] = []
        for s in strategies:
            key = batch_key(s)
            seats.append(s if key is None else QueuedStrategy(s, key, inbox))
        race = Race(setup, seats, seed, lap_rows)
        queued = [seat for seat in seats if isinstance(seat, QueuedStrategy)]
        if not queued:  # nothing to ask for in batches: the race runs now, on its own, at full speed
            logs[i] = race.run()
            continue
        for seat in queued:
            seat.env = race.env
        races[i], inboxes[i] = race, inbox
    live = list(races)
    while live:
        waiting = []
        for i in live:
            env, inbox = races[i].env, inboxes[i]
            step, peek = env.step, env.peek
            while not inbox and peek() != _NEVER:
                step()
            if inbox:
                waiting.append(i)
            else:
                logs[i] = races.pop(i).run()  # the queue is empty: this only classifies the finish
        live = waiting
        answer_all([r for i in live for r in inboxes[i]])
        for i in live:
            inboxes[i].clear()
    return [log for log in logs if log is not None]


def answer_all(requests: Sequence[DecisionRequest]) -> None:
    """Answer open requests with one ``decide_batch`` call per key, in the order of first appearance."""
    groups: dict[Hashable, list[DecisionRequest]] = {}
    for r in requests:
        groups.setdefault(r.owner.key, []).append(r)  # type: ignore[attr-defined]
    for group in groups.values():
        strategy = group[0].owner.strategy  # type: ignore[attr-defined]  # any of one key decides alike
        try:
            of = getattr(strategy, "decide_batch_of", None)
            if of is not None:  # each row with its own strategy (its own rng)
                decisions = list(of([r.owner.strategy for r in group], [r.obs for r in group]))  # type: ignore[attr-defined]
            else:
                decisions = list(strategy.decide_batch([r.obs for r in group]))
            if len(decisions) != len(group):
                raise ValueError(f"decide_batch returned {len(decisions)} decisions for {len(group)} observations")
        except BaseException as exc:  # a strategy's bug retires its cars, never the batch
            if isinstance(exc, GeneratorExit) or (isinstance(exc, KeyboardInterrupt) and user_interrupted()):
                raise
            for r in group:
                r.refuse(exc)
            continue
        for r, d in zip(group, decisions, strict=True):
            r.answer(d)

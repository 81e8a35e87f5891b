"""The race: a SimPy environment in which every car is a process.

A car's generator reads like its race: cross the line, look at the timing screen, decide;
maybe pit (queue for a charger, charge); drive the lap; cross the line again. ``env.now``,
in seconds from the moment the first car crossed the line at the rolling start, is the only
clock.

Laps start and end at the sector divider before the pit lane (the paper's convention), so
the pit decision is taken at the lap start and a pit lap costs its free-air lap plus the
pit-lane loss, the queue wait and the exact charge time.

Who races whom: at its lap start a car interacts with the nearest car ahead of it in the
race that is on track this lap (not pitting), if that car crossed the same line at most the
interaction horizon earlier; otherwise it drives in free air. A pair is resolved when its
follower crosses the line — the leader has decided by then — with the lap model:
``gap_after`` fixes the follower's next crossing relative to the lap the pair assumed for
its leader, so a train is resolved front to back and its tow gains do not add up. A leader
at the head of a train takes its lap time from the pair; if that differs from the free-air
lap it was driving, its process is interrupted with the new time (never with the free-air
model, whose pair laps are free laps). Cars a lap apart do not interact (a limitation;
lapping is rare in these races).

Randomness comes only from the seed: a SeedSequence spawns, in this fixed order, one
generator for the start jitter and then two per car in starting order (lap-time noise,
the strategy's own); racesim.seeding keeps a seed's draws for the next race of that seed.
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass
from typing import Any

import simpy

from lapmodel.charger import ChargeCurve
from lapmodel.interrupts import user_interrupted
from lapmodel.transition import LapOutcome
from racesim.charging import ChargerBank
from racesim.log import RaceLog
from racesim.observe import TimingBoard
from racesim.race_setup import RaceSetup, SteppedStrategy, make_strategies, prepare, reset_strategy
from racesim.results import CarResult, LapRecord
from racesim.seeding import race_draws, strategy_generator
from strategies.base import CarInfo, Decision, Strategy

__all__ = ["ENERGY_TOL", "CarStanding", "MIN_FOLLOW_GAP_S", "Race", "RaceSetup", "make_strategies", "prepare", "run_race"]
# RaceSetup, prepare and make_strategies live in racesim.race_setup and are re-exported here.

ENERGY_TOL = 1e-9
"""Round-off allowed when a plan ends exactly at the reserve (sums of 45 fractions)."""

MIN_FOLLOW_GAP_S = 1e-3
"""Timing resolution: noise never turns a pair's kept order (gap_after >= 0) into a pass,
nor a pass into none; the pair stays at least this far apart (a transponder's 1 ms)."""




@dataclass(frozen=True)
class CarStanding:
    """A car's state at this moment of the race (:meth:`Race.standing`)."""

    name: str
    index: int
    status: str          # "running", "finished" or "retired"
    laps: int            # laps completed
    soc: float           # true state of charge at its latest line crossing
    finish_time: float   # NaN until it finishes
    line_time: float | None  # when it crossed the line of lap ``laps``; None before its start
    out: bool            # retired or finished: off the timing screen


class _Lap:
    """What a car's current lap start decided and its pair resolved: rewritten at every lap
    start, read by the cars behind it (its start, budget and end) until its next one."""

    __slots__ = ("start", "end", "budget", "soc_start", "used", "charged", "queue_s", "charge_s", "pitted",
                 "clamped", "clipped", "interacting", "leader", "decision", "on_track", "head")

    def __init__(self) -> None:
        self.start = self.end = 0.0
        self.budget = self.soc_start = self.used = self.charged = 0.0
        self.queue_s = self.charge_s = 0.0
        self.pitted = self.clamped = self.clipped = self.interacting = False
        self.on_track = False
        """On the road this lap (not in the pit lane); False again once it crosses the line."""
        self.head = True
        """At the head of a train: its pair's lap may still move its crossing."""
        self.leader: int | None = None
        self.decision: Decision | None = None


class _Car:
    """One car's true state during a race (mutable; never shown to other strategies)."""

    __slots__ = ("index", "name", "strategy", "curve", "soc", "laps", "pit_stops", "charged_total",
                 "status", "reason", "finish_time", "process", "noise", "line", "lap")

    process: simpy.Process
    """The car's SimPy process (set when the race starts it)."""

    def __init__(self, index: int, name: str, strategy: Strategy | SteppedStrategy, curve: ChargeCurve, soc: float,
                 laps: int, pit_stops: int, noise: Sequence[float]) -> None:
        self.index, self.name, self.strategy, self.curve = index, name, strategy, curve
        self.soc, self.laps, self.pit_stops = soc, laps, pit_stops
        self.charged_total = 0.0
        self.status, self.reason = "running", ""
        self.finish_time = math.nan
        self.noise = noise
        self.line: tuple[int, float | None, int | None] = (1, None, None)
        """(position, gap ahead, car ahead) at the latest crossing."""
        self.lap = _Lap()
        """The current lap's scratch (one object a car, rewritten at each lap start)."""


class Race:
    """One race of a scenario with given strategies and seed.

    Args:
        setup: the scenario's prepared physics and ζ.
        strategies: one per car, in starting order (fresh or reusable; each is ``reset``).
        seed: the seed of every random draw (default: the scenario's).
        lap_rows: keep a row of laps.parquet for each car-lap; without them the log holds the
            events and the classification only (all that a tournament's races need).
    """

    def __init__(self, setup: RaceSetup, strategies: Sequence[Strategy | SteppedStrategy], seed: int | None = None,
                 lap_rows: bool = True) -> None:
        sc = setup.scenario
        n = len(sc.cars)
        if len(strategies) != n:
            raise ValueError(f"{n} cars need {n} strategies, got {len(strategies)}")
        self.setup = setup
        self.laps = sc.race.laps
        self.env = simpy.Environment()
        self.bank = ChargerBank(self.env, sc.chargers.count)
        self.log = RaceLog([c.name for c in sc.cars], setup.capacities_kwh)
        self._lap_rows = lap_rows
        self._horizon = sc.constants.interaction_horizon_s
        self._reserve = sc.constants.battery_reserve
        self._lo, self._hi = sc.constants.energy_min, sc.constants.energy_max
        self._pit_loss = setup.info.pit_loss_s
        self._model = setup.info.lap_model
        draws = race_draws(int(sc.race.seed if seed is None else seed), n, self.laps,
                           float(sc.noise.lap_time_sigma_s), sc.noise.start_gap_jitter_s > 0)
        jitter = draws.jitter
        restart = sc.state.restart([c.name for c in sc.cars]) if sc.state is not None else None
        self.cars: list[_Car] = []
        for i, (spec, strategy) in enumerate(zip(sc.cars, strategies, strict=True)):
            car = _Car(i, spec.name, strategy, setup.curves[i], spec.soc, 0, 0, draws.noise[i])
            if restart is not None:  # a race from a mid-race state (racesim/state.py)
                car.soc, car.laps, car.pit_stops = restart.soc[i], restart.laps[i], restart.pit_stops[i]
            reset_strategy(strategy, CarInfo(spec.name, i, spec.vehicle or sc.race.vehicle, setup.capacities_kwh[i]),
                           setup.info, strategy_generator(draws.strategy_seeds[i]))
            self.cars.append(car)
        # Rolling start (docs/sources.md, section 6): cars cross at race speed, each
        # start_gap_s behind the car ahead plus the seed's jitter, never ahead of it.
        starts, t = [], 0.0
        for i, spec in enumerate(sc.cars):
            if i > 0:
                t += max(0.0, spec.start_gap_s + sc.noise.start_gap_jitter_s * float(jitter[i]))
            starts.append(t)
        self._starts = starts
        grid = [(i + 1, sc.cars[i + 1].start_gap_s) if i + 1 < n else None for i in range(n)]
        if restart is not None:  # a rolling restart with the state's measured gaps, no jitter
            self._starts, grid = list(restart.start_s), list(restart.grid_behind)
        self.board = TimingBoard(n, self.laps, [c.laps for c in self.cars], [c.soc for c in self.cars],
                                 setup.inverse, setup.curves, self._pit_loss,
                                 setup.reference, setup.k_pos, grid)
        if restart is not None:
            self.board.pit_stops = list(restart.pit_stops)
        for car in self.cars:
            car.process = self.env.process(self._drive(car))

    # ------------------------------------------------------------------ running
    def run(self) -> RaceLog:
        """Run the race to the end; the log holds every lap and event."""
        self.env.run()
        self.log.finish([self._result(car) for car in self.cars])
        return self.log

    def _result(self, car: _Car) -> CarResult:
        cap = self.setup.capacities_kwh[car.index]
        done = car.status == "finished"
        return CarResult(name=car.name, strategy=getattr(car.strategy, "name", type(car.strategy).__name__),
                         position=0, race_time_s=car.finish_time if done else None, pit_stops=car.pit_stops,
                         energy_charged=car.charged_total, energy_charged_kwh=car.charged_total * cap,
                         final_soc=car.soc, final_energy_kwh=car.soc * cap, laps=car.laps, status=car.status,
                         reason=car.reason, start_position=car.index + 1)

    def standing(self, index: int) -> CarStanding:
        """Car ``index`` as it stands now: status, laps, true SoC, latest line time.

        For observers outside the strategies (the RL environment's reward shaping); the
        strategies themselves only ever see the timing screen.
        """
        car = self.cars[index]
        return CarStanding(car.name, index, car.status, car.laps, car.soc, car.finish_time,
                           self.board.times[index].get(car.laps), self.board.out[index])

    # ------------------------------------------------------------------ a car's race
    def _drive(self, car: _Car) -> Generator[simpy.Event, Any, None]:
        """The car's process: the race as it happens to this car."""
        env = self.env
        if self._starts[car.index] > 0.0:
            yield env.timeout(self._starts[car.index])
        self._cross_line(car, first=True)
        while car.laps < self.laps:
            if not (yield from self._begin_lap(car)):
                return
            if car.lap.pitted:
                yield from self._pit_stop(car)
                car.lap.end = env.now + self._lap_noise(car, self._model.free_lap(car.lap.budget)[0])
            while True:
                try:
                    yield env.timeout(car.lap.end - env.now)
                    break
                except simpy.Interrupt:  # the pair's lap moved this leader's crossing
                    continue
            self._cross_line(car)

    def _pit_stop(self, car: _Car) -> Generator[simpy.Event, Any, None]:
        """Queue for a charger (FIFO), charge exactly along the curve, drive out of the pit lane."""
        env = self.env
        entry = env.now
        self.log.event(entry, car.index, "pit_entry", car.laps + 1, soc_before=car.lap.soc_start)
        with self.bank.request() as req:
            yield req
            car.lap.queue_s = env.now - entry
            target = min(1.0, car.lap.soc_start + car.lap.charged)
            car.lap.charged = target - car.lap.soc_start
            car.lap.charge_s = car.curve.time_to_charge(car.lap.soc_start, target)
            self.log.event(env.now, car.index, "charger_start", car.laps + 1, req.charger_id,
                           detail=f"soc {car.lap.soc_start:.4f} -> {target:.4f}",
                           soc_before=car.lap.soc_start, soc_after=target, wait_s=car.lap.queue_s)
            yield env.timeout(car.lap.charge_s)
            self.log.event(env.now, car.index, "charger_end", car.laps + 1, req.charger_id,
                           soc_before=car.lap.soc_start, soc_after=target, duration_s=car.lap.charge_s)
        yield env.timeout(self._pit_loss)
        self.log.event(env.now, car.index, "pit_exit", car.laps + 1, soc_after=target,
                       duration_s=env.now - entry)

    def _lap_noise(self, car: _Car, lap_time: float) -> float:
        return lap_time + car.noise[car.laps]

    # ------------------------------------------------------------------ the line
    def _cross_line(self, car: _Car, first: bool = False) -> None:
        now = self.env.now
        car.lap.on_track = False
        if not first:
            car.laps += 1
        car.line = self.board.cross(car.index, car.laps, now)
        if first:
            return
        position, gap, _ = car.line
        lap_time = now - car.lap.start
        car.soc = car.lap.soc_start + car.lap.charged - car.lap.used  # energy balance of the lap
        car.charged_total += car.lap.charged
        if car.lap.pitted:
            car.pit_stops += 1
        self.board.lap_done(car.index, lap_time, car.lap.queue_s, car.lap.charge_s, car.lap.pitted)
        d = car.lap.decision
        if d is None:
            raise RuntimeError(f"{car.name} crossed the line of a lap it never decided")
        if self._lap_rows:
            self._log_lap(car, now, lap_time, position, gap, d)
        self._log_overtakes(car, now)
        if car.laps >= self.laps:
            car.status, car.finish_time = "finished", now
            self.log.event(now, car.index, "finished", car.laps, detail=f"position {position}",
                           position=position)

    def _log_lap(self, car: _Car, now: float, lap_time: float, position: int, gap: float | None,
                 d: Decision) -> None:
        self.log.lap(LapRecord(
            car=car.name, lap=car.laps, start_s=car.lap.start, end_s=now, lap_time_s=lap_time,
            position=position, gap_ahead_s=gap, soc_start=car.lap.soc_start, energy_used=car.lap.used,
            energy_charged=car.lap.charged, soc_end=car.soc, budget=car.lap.budget, pitted=car.lap.pitted,
            queue_time_s=car.lap.queue_s, charge_time_s=car.lap.charge_s, interacting=car.lap.interacting,
            leader=None if car.lap.leader is None else self.cars[car.lap.leader].name, clamped=car.lap.clamped,
            budget_clipped=car.lap.clipped, decision_energy=d.energy, decision_gap_target=d.gap_target,
            pit_threshold_delta=d.pit_threshold_delta, charge_delta=d.charge_delta))

    def _log_overtakes(self, car: _Car, now: float) -> None:
        """Cars that crossed the previous line ahead of this one and have not crossed this one."""
        board, k = self.board, car.laps
        before = board.crossings[k - 1]
        mine = before.index(car.index)
        if mine == 0 or board.crossings[k][:mine] == before[:mine]:
            return  # the cars ahead at the last line crossed this one first, in the same order
        done = set(board.crossings[k])
        for other in before[:mine]:
            if other not in done and not board.out[other]:
                self.log.event(now, car.index, "overtake", k, other=self.cars[other].name,
                               detail="in the pit lane" if self.cars[other].lap.pitted else "on track")

    # ------------------------------------------------------------------ a lap start
    def _begin_lap(self, car: _Car) -> Generator[simpy.Event, Decision, bool]:
        """Observe, decide, resolve the lap; False when the car retires here.

        A generator: a strategy decided from outside the race (racesim.rl.env) returns
        an untriggered event from ``decide``, and the car waits for the Decision it carries.
        """
        now = self.env.now
        board, k = self.board, car.laps
        order = board.crossings[k]
        me = len(order) - 1
        position, gap_ahead, ahead = car.line  # classified at the line a moment ago
        obs = board.observation(car.index, k, car.soc, gap_ahead, ahead, position)
        try:
            d = car.strategy.decide(obs)
            if isinstance(d, simpy.Event):  # the one stepping hook: an env answers it
                d = yield d
        except BaseException as exc:  # a strategy's bug (sys.exit included) retires its car, never the race
            if isinstance(exc, GeneratorExit) or (isinstance(exc, KeyboardInterrupt) and user_interrupted()):
                raise  # the race is being closed, or the user's Ctrl-C: that stops the command
            return self._retire(car, f"strategy raised {type(exc).__name__}: {exc}")
        problem = _invalid(d)
        if problem:
            return self._retire(car, f"invalid decision: {problem}")
        car.lap.decision = d
        soc = car.soc
        # eqs. 10-11: E_charge = Ê_charge + ΔE_charge, E_pit = Ê_pit + ΔE_pit (deviations from ζ)
        charge = min(max(obs.ref_charge + d.charge_delta, 0.0), 1.0 - soc)
        car.lap.pitted = soc < obs.ref_pit_threshold + d.pit_threshold_delta and charge > 0.0
        car.lap.charged = charge if car.lap.pitted else 0.0
        car.lap.queue_s = car.lap.charge_s = 0.0
        car.lap.soc_start, car.lap.start = soc, now
        leader = None if car.lap.pitted else self._on_track_ahead(order, me, k, now)
        car.lap.interacting = leader is not None
        car.lap.clamped = car.lap.clipped = False
        if leader is not None:
            lead = self.cars[leader]
            if d.energy is not None:
                budget = d.energy  # a follower's budget is its own (the paper bounds leaders only)
            elif d.gap_target is not None:
                budget, car.lap.clamped = self._model.follower_energy_for(now - lead.lap.start, lead.lap.budget,
                                                                      d.gap_target)
            else:  # _invalid turns such a decision away
                return self._retire(car, "invalid decision: neither energy nor gap_target given")
            outcome = self._model.lap(now - lead.lap.start, lead.lap.budget, budget)  # ρ, eq. 6
            used = outcome.energy_used[1]
            car.lap.clamped = car.lap.clamped or outcome.clamped
        else:
            if d.energy is not None:
                budget = d.energy
            elif ahead is not None and gap_ahead is not None and d.gap_target is not None:
                ref = self.cars[ahead]
                budget, car.lap.clamped = self._model.follower_energy_for(gap_ahead, ref.lap.budget, d.gap_target)
            else:
                return self._retire(car, "invalid decision: gap_target given with no car ahead")
            clipped = min(max(budget, self._lo), self._hi)  # eq. 8: ΔE_min <= ΔE_b <= ΔE_max
            car.lap.clipped, budget = clipped != budget, clipped
            lap_time, used = self._model.free_lap(budget)
        after = soc + car.lap.charged
        if after - used < self._reserve - ENERGY_TOL:
            return self._retire(car, f"battery would fall below the reserve: soc {after:.4f} - lap "
                                     f"{used:.4f} < {self._reserve:.4f}")
        car.lap.budget, car.lap.used, car.lap.leader = budget, used, leader
        if leader is not None:
            self._resolve_pair(self.cars[leader], car, outcome, now)
        elif not car.lap.pitted:
            car.lap.end = now + self._lap_noise(car, lap_time)
        car.lap.head = leader is None
        car.lap.on_track = not car.lap.pitted
        return True

    def _on_track_ahead(self, order: list[int], me: int, k: int, now: float) -> int | None:
        """The nearest car ahead on track this lap within the horizon, or None (free air)."""
        for o in reversed(order[:me]):
            other = self.cars[o]
            if self.board.out[o] or other.laps != k or not other.lap.on_track:
                continue  # retired, finished, or in the pit lane: not on the road ahead
            return o if now - other.lap.start <= self._horizon else None
        return None

    def _resolve_pair(self, lead: _Car, car: _Car, outcome: LapOutcome, now: float) -> None:
        """Fix the follower's crossing from the pair's lap (and the leader's, at a train's head).

        ``gap_after`` is relative to the leader's lap as the pair drove it. At a train's head
        that is the leader's crossing. Further back the leader's crossing was fixed by its own
        leader, and the follower is timed from the lap the pair assumed for it: timed from the
        leader's actual crossing, every car of a train would add its tow gain to the one ahead's,
        and the tenth car of a train would lap seconds faster than flat out. A follower the pair
        keeps behind stays behind its leader's actual crossing; one the pair lets pass passes
        only if it still gets there first.
        """
        pair_end = lead.lap.start + self._lap_noise(lead, outcome.lap_time[0])
        if lead.lap.head:
            lead.lap.used = outcome.energy_used[0]
            lead.lap.head = False  # resolved: a car further back cannot move it again
            if pair_end != lead.lap.end:
                lead.lap.end = pair_end
                lead.process.interrupt("pair lap")
        gap = outcome.gap_after + car.noise[car.laps]
        if outcome.gap_after >= 0.0:
            gap = max(gap, MIN_FOLLOW_GAP_S)
        else:
            gap = min(gap, -MIN_FOLLOW_GAP_S)
        end = pair_end + gap
        if gap > 0.0 or end > lead.lap.end - MIN_FOLLOW_GAP_S:  # behind it at the line
            end = max(end, lead.lap.end + MIN_FOLLOW_GAP_S)
        car.lap.end = end

    def _retire(self, car: _Car, reason: str) -> bool:
        car.status, car.reason = "retired", reason
        self.board.out[car.index] = True
        self.log.event(self.env.now, car.index, "retired", car.laps, detail=reason)
        return False


def _invalid(d: object) -> str | None:
    """Why a decision cannot be driven, or None."""
    if d.__class__ is Decision:  # the common case, checked cheaply: x - x == 0 iff x is finite
        e, a, b = d.energy, d.pit_threshold_delta, d.charge_delta
        if (e.__class__ is float and 0.0 < e <= 1.0 and d.gap_target is None
                and a.__class__ is float and a - a == 0.0 and b.__class__ is float and b - b == 0.0):
            return None
    if not isinstance(d, Decision):
        return f"expected a Decision, got {type(d).__name__}"
    for name in ("energy", "gap_target", "pit_threshold_delta", "charge_delta"):
        v = getattr(d, name)
        if v is None and name in ("energy", "gap_target"):
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            return f"{name} must be a finite number, got {v!r}"
    if d.energy is None and d.gap_target is None:
        return "neither energy nor gap_target given"
    if d.energy is not None and not 0.0 < d.energy <= 1.0:
        return f"energy must lie in (0, 1], got {d.energy!r}"
    return None

def run_race(setup: RaceSetup, seed: int | None = None,
             strategies: Sequence[Strategy] | None = None) -> RaceLog:
    """Run one race of the prepared scenario (its seed unless given) and return its log."""
    if strategies is None:
        strategies = make_strategies(setup.scenario)
    return Race(setup, strategies, seed).run()

"""The lap-transition dataset: boundary conditions sampled, each solved as a two-car lap game.

A sample is one lap of a leader and the follower ``gap`` seconds behind it (the paper's
rho, eq. 6): inputs ``(gap, leader budget, follower budget)``, outputs both lap times, both
energies used and the gap at the next line (``t_follower - t_leader``). The game's cars are
A = leader (starts at t = 0) and B = follower (starts at ``t = gap``), so the game's
``gap = t_B - t_A`` is the follower's positive gap and its ``gap_end`` is ``gap_after``.

The design (:class:`Design`) samples the gap, the leader's budget and the free-air lap-time
difference ``dt = T_free(e_f) - T_free(e_l)`` rather than the follower's budget itself: with
budgets drawn independently most pairs would differ by tens of seconds a lap (3 % is 138 s,
9 % is 97 s at Zandvoort) and never race each other, while the race asks mostly for pairs a
few seconds apart. ``dt`` is drawn within what the follower's budget range allows at that
leader budget, so no sample is wasted at a bound. The training design is a scrambled Sobol
sequence (a prefix of it is the same for any sample count, so a build can be extended); the
test design is an independent uniform random draw; a few training samples are solved again
from other warm starts to measure the repeat-solve noise.

Rows (:data:`COLUMNS`) are written in chunks to ``<out>.parts/``, each chunk atomically, and
merged into ``out`` at the end (atomically) by :mod:`lapmodel.surrogate.store`, so an
interrupted build continues where it stopped and never duplicates or drops a sample; a
failed solve is a row with its status.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from lapmodel.defaults import DEFAULT_TRACK, DEFAULT_VEHICLE
from lapmodel.errors import InputError, RacesimError

if TYPE_CHECKING:  # the game pulls in CasADi: imported only where a solve happens
    from lapmodel.nash.lap_game import LapGame
    from lapmodel.track.circuit import Track
    from lapmodel.vehicle import VehicleParams

SCHEMA_NAME = "racesim.lapdataset/1"
TEST_ID_OFFSET = 1_000_000
"""Test-design sample ids start here, so train and test ids never meet."""

EXTENSION_ID_OFFSET = 2_000_000
"""Sample ids of a design's extension (:func:`extension_design`) start here, its test samples
at ``EXTENSION_ID_OFFSET + TEST_ID_OFFSET``."""

START_OFFSETS_M = (0.8, 0.4, 1.4)
"""Lateral offsets of the follower's first guess (game.toml ``follower_offset_m``) for the
repeat solves: repeat 0 is the shipped game's start, the others move it."""


@dataclass(frozen=True)
class Design:
    """The domain of a sampling design (the sample counts are given to :func:`make_tasks`).

    Attributes:
        gap_s: (lo, hi) follower's gap behind the leader at the line, s. The low end is the
            collision ellipse's t_min (closer, a car cannot be behind on the same line); the
            high end is beyond the 2 s interaction horizon.
        leader_energy: (lo, hi) leader's budget, fraction of capacity (the paper's 3-9 %).
        follower_energy: (lo, hi) follower's budget, fraction (wider than the leader's).
        dt_free_s: (lo, hi) free-air lap-time difference follower minus leader, s.
        gap_power: gaps are ``lo + (hi - lo) * u ** gap_power``: > 1 puts more samples close
            up, where the slipstream and the overtake make the outcome change fastest.
        focus_share: the share of samples drawn from the focus box instead of the whole
            domain (0: none). A sample's box is drawn apart from its point, so each box's
            points keep their design's spread.
        focus_gap_s, focus_leader_energy, focus_dt_free_s: the focus box, inside the domain:
            where the race's interacting laps lie (in the paper's race on the follower
            surrogate: gaps 0.15-0.3 s, leaders at 6-7.5 %, followers 1-3.4 s slower in free
            air; attacks faster), with margins.
    """

    gap_s: tuple[float, float] = (0.15, 2.5)
    leader_energy: tuple[float, float] = (0.03, 0.09)
    follower_energy: tuple[float, float] = (0.03, 0.11)
    dt_free_s: tuple[float, float] = (-4.0, 3.0)
    gap_power: float = 1.5
    focus_share: float = 0.0
    focus_gap_s: tuple[float, float] = (0.15, 1.0)
    focus_leader_energy: tuple[float, float] = (0.05, 0.08)
    focus_dt_free_s: tuple[float, float] = (-1.0, 5.0)

    def focus(self) -> Design:
        """The focus box as a design of its own."""
        lo, hi = self.dt_free_s
        return dataclasses.replace(self, gap_s=self.focus_gap_s, leader_energy=self.focus_leader_energy,
                                   dt_free_s=(max(lo, self.focus_dt_free_s[0]), min(hi, self.focus_dt_free_s[1])),
                                   focus_share=0.0)

    def __post_init__(self) -> None:
        if not 0.0 <= self.focus_share <= 1.0:
            raise InputError(f"design: focus_share: must lie in [0, 1], got {self.focus_share!r}")
        for name, outer in (("focus_gap_s", "gap_s"), ("focus_leader_energy", "leader_energy")):
            (lo, hi), (o_lo, o_hi) = getattr(self, name), getattr(self, outer)
            if not o_lo <= lo < hi <= o_hi:
                raise InputError(f"design: {name}: must lie inside {outer} {(o_lo, o_hi)!r}, got {(lo, hi)!r}")
        for name in ("gap_s", "leader_energy", "follower_energy", "dt_free_s", "focus_dt_free_s"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise InputError(f"design: {name}: need lo < hi, got {(lo, hi)!r}")
        if not self.gap_s[0] > 0:
            raise InputError(f"design: gap_s: must start above 0, got {self.gap_s!r}")
        if not self.gap_power > 0:
            raise InputError(f"design: gap_power: must be > 0, got {self.gap_power!r}")


@dataclass(frozen=True)
class Task:
    """One solve to do: a sample (or a repeat of one) and its boundary conditions."""

    sample_id: int
    repeat: int
    split: str
    gap_s: float
    leader_energy: float
    follower_energy: float


LapTimeFn = Callable[[np.ndarray], np.ndarray]
"""Vectorised free-air lap time of a budget (``Frontier.lap_times_at``)."""


def budget_for_dt(lap_time: LapTimeFn, e_lead: np.ndarray, dt: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Follower budgets whose free-air lap is ``dt`` slower than the leader's (bisection)."""
    target = lap_time(e_lead) + dt
    a, b = np.full_like(dt, lo), np.full_like(dt, hi)
    for _ in range(50):  # lap time falls with budget; 50 halvings of 8 % reach 1e-16
        mid = 0.5 * (a + b)
        slower = lap_time(mid) > target
        a, b = np.where(slower, mid, a), np.where(slower, b, mid)
    return 0.5 * (a + b)


def design_points(design: Design, unit: np.ndarray, lap_time: LapTimeFn,
                  in_focus: np.ndarray | None = None) -> np.ndarray:
    """Map points of the unit cube (n, 3) to (gap, leader budget, follower budget); the rows
    ``in_focus`` (bool, n) into the design's focus box."""
    if in_focus is not None and np.any(in_focus):
        out = design_points(design, unit, lap_time)
        out[in_focus] = design_points(design.focus(), np.asarray(unit)[in_focus], lap_time)
        return out
    u = np.asarray(unit, dtype=float)
    g_lo, g_hi = design.gap_s
    gap = g_lo + (g_hi - g_lo) * u[:, 0] ** design.gap_power
    e_l = design.leader_energy[0] + (design.leader_energy[1] - design.leader_energy[0]) * u[:, 1]
    f_lo, f_hi = design.follower_energy
    t_l = lap_time(e_l)
    # the dt the follower's budget range allows at this leader budget, cut to the design's
    dt_lo = np.maximum(design.dt_free_s[0], lap_time(np.full_like(e_l, f_hi)) - t_l)
    dt_hi = np.minimum(design.dt_free_s[1], lap_time(np.full_like(e_l, f_lo)) - t_l)
    dt = dt_lo + (dt_hi - dt_lo) * u[:, 2]
    e_f = budget_for_dt(lap_time, e_l, dt, f_lo, f_hi)
    return np.column_stack([gap, e_l, e_f])


def extension_design(design: Design, dt_band: tuple[float, float], lap_time: LapTimeFn) -> Design:
    """The design over a band of free-air differences beside ``design``'s, to extend a build.

    It keeps the design's gaps, follower budgets and focus gaps; its focus box spans the whole
    band. Its leaders are those whose follower budgets reach across the whole band (at
    Zandvoort a leader under 3.4 % cannot have a follower 8 s slower on 3 % or more), so no
    sample is pinned at a budget bound.

    Raises:
        InputError: the band does not join the design's into one interval, lies inside it,
            or no leader budget reaches across it.
    """
    lo, hi = (float(v) for v in dt_band)
    d_lo, d_hi = design.dt_free_s
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InputError(f"--extend-dt-band: need finite LO < HI, got {dt_band!r}")
    if lo > d_hi or hi < d_lo:
        raise InputError(f"--extend-dt-band: must touch the design's band {design.dt_free_s!r} (one interval "
                         f"of free-air differences for the surrogate), got {(lo, hi)!r}")
    if d_lo <= lo and hi <= d_hi:
        raise InputError(f"--extend-dt-band: lies inside the design's band {design.dt_free_s!r}, got {(lo, hi)!r}")
    leaders = np.linspace(*design.leader_energy, 4001)
    f_lo, f_hi = design.follower_energy
    reach = ((lap_time(np.full_like(leaders, f_lo)) - lap_time(leaders) >= hi)
             & (lap_time(np.full_like(leaders, f_hi)) - lap_time(leaders) <= lo))
    if not reach.any():
        raise InputError(f"--extend-dt-band: no leader budget in {design.leader_energy!r} has follower budgets "
                         f"{design.follower_energy!r} across {(lo, hi)!r}")
    # rounded inwards to 0.1 % of capacity, a figure that reads in the build's metadata
    l_lo = math.ceil(float(leaders[reach].min()) * 1000 - 1e-9) / 1000
    l_hi = math.floor(float(leaders[reach].max()) * 1000 + 1e-9) / 1000
    fl_lo, fl_hi = design.focus_leader_energy
    focus_leader = (max(fl_lo, l_lo), min(fl_hi, l_hi))
    if not focus_leader[0] < focus_leader[1]:
        focus_leader = (l_lo, l_hi)
    return dataclasses.replace(design, dt_free_s=(lo, hi), leader_energy=(l_lo, l_hi), focus_dt_free_s=(lo, hi),
                               focus_leader_energy=focus_leader)


def extension_rows(table: pa.Table) -> pa.Table:
    """The rows of a build's extension (:func:`extension_design`): sample ids from
    :data:`EXTENSION_ID_OFFSET` on."""
    import pyarrow.compute as pc

    return table.filter(pc.greater_equal(table["sample_id"], EXTENSION_ID_OFFSET))


def build_domain(build: dict[str, Any]) -> dict[str, tuple[float, float]]:
    """The domain a build's rows cover, from its metadata's ``build``: its design's ranges,
    the band of free-air differences joined with its extension's."""
    raw = build.get("design")
    domain = {k: (float(v[0]), float(v[1])) for k, v in (raw if isinstance(raw, dict) else {}).items()
              if isinstance(v, list) and len(v) == 2}
    ext = build.get("extension")
    if isinstance(ext, dict) and isinstance(ext.get("design"), dict) and "dt_free_s" in domain:
        e_lo, e_hi = (float(v) for v in ext["design"]["dt_free_s"])
        domain["dt_free_s"] = (min(domain["dt_free_s"][0], e_lo), max(domain["dt_free_s"][1], e_hi))
    return domain


def make_tasks(design: Design, lap_time: LapTimeFn, n_train: int, n_test: int, n_repeat: int,
               seed: int | list[int], id_offset: int = 0) -> list[Task]:
    """Every solve of a build, in a fixed order that mixes train, test and repeats.

    The order interleaves the three by their fraction done, so a build stopped early
    still holds a test set and some repeats in proportion. ``id_offset`` starts the sample
    ids of a design that extends another (:data:`EXTENSION_ID_OFFSET`).
    """
    from scipy.stats import qmc

    for name, n in (("samples", n_train), ("test_samples", n_test), ("repeats", n_repeat)):
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise InputError(f"--{name.replace('_', '-')}: must be an integer >= 0, got {n!r}")
    if n_repeat > n_train:
        raise InputError(f"--repeats: at most --samples ({n_train}), got {n_repeat}")
    seeds = np.random.SeedSequence(seed if isinstance(seed, list) else int(seed)).spawn(3)
    with warnings.catch_warnings():  # Sobol balance warnings for counts that are no power of 2
        warnings.simplefilter("ignore")
        unit_train = qmc.Sobol(3, scramble=True, seed=np.random.default_rng(seeds[0])).random(n_train)
    unit_test = np.random.default_rng(seeds[1]).random((n_test, 3))
    focus = np.random.default_rng(seeds[2]).random(n_train + n_test) < design.focus_share
    train = design_points(design, unit_train, lap_time, focus[:n_train]) if n_train else np.zeros((0, 3))
    test = design_points(design, unit_test, lap_time, focus[n_train:]) if n_test else np.zeros((0, 3))
    keyed: list[tuple[float, int, Task]] = []
    for i, x in enumerate(train):
        keyed.append(((i + 0.5) / n_train, 0, Task(id_offset + i, 0, "train", *map(float, x))))
    for j, x in enumerate(test):
        keyed.append(((j + 0.5) / n_test, 1, Task(id_offset + TEST_ID_OFFSET + j, 0, "test", *map(float, x))))
    for i in range(n_repeat):  # a Sobol prefix is spread over the design already
        for r in range(1, len(START_OFFSETS_M)):
            keyed.append(((i + 0.5) / n_repeat, 1 + r, Task(id_offset + i, r, "train", *map(float, train[i]))))
    keyed.sort(key=lambda item: (item[0], item[1]))
    return [task for _, _, task in keyed]


COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("sample_id", pa.int64()), ("repeat", pa.int32()), ("split", pa.string()),
    ("gap_s", pa.float64()), ("leader_energy", pa.float64()), ("follower_energy", pa.float64()),
    ("status", pa.string()), ("lap_time_leader_s", pa.float64()), ("lap_time_follower_s", pa.float64()),
    ("energy_used_leader", pa.float64()), ("energy_used_follower", pa.float64()),
    ("gap_after_s", pa.float64()), ("free_lap_time_leader_s", pa.float64()),
    ("free_lap_time_follower_s", pa.float64()), ("free_energy_used_leader", pa.float64()),
    ("free_energy_used_follower", pa.float64()), ("iterations", pa.int64()),
    ("nash_gap_s", pa.float64()), ("solve_time_s", pa.float64()), ("message", pa.string()),
)
"""The dataset's columns. ``status`` is "solved" (verified Nash equilibrium), "unverified"
(converged but the Nash-gap check failed) or the failure ("error: <status>"); only
"solved" rows are results, the others are kept to be counted and reported."""

GAME_COLUMNS: tuple[tuple[str, pa.DataType], ...] = (
    ("leader", pa.string()), ("order_change", pa.bool_()), ("commitment", pa.string()),
    ("follower_regret_s", pa.float64()), ("leader_gain_best_s", pa.float64()),
    ("follower_violation", pa.float64()), ("pool_size", pa.int64()), ("rounds", pa.int64()),
    ("solve_cpu_s", pa.float64()),
    ("leader_plan_time_s", pa.float64()), ("leader_delay_s", pa.float64()), ("leader_overrun", pa.float64()),
    ("leader_excess_time_s", pa.float64()), ("leader_dtde_s", pa.float64()), ("follower_delay_s", pa.float64()),
)
"""The Stackelberg rows' further columns (``method = "stackelberg"``): the leader ("A", the car
ahead), whether the order at the line changed, the leader's commitment, the certificate
(:mod:`lapmodel.nash.stackelberg`: ``status`` is "solved" when it holds, "unverified" when not),
the follower answer's largest violation, the pool's size and the rounds run. ``iterations`` is
-1 and ``nash_gap_s`` NaN: there is no Nash gap in a leader-follower game. ``solve_cpu_s`` is
the solve's CPU time in its worker process (``solve_time_s`` is wall time, which other jobs on
the machine stretch). The leader's lap time is its committed plan's own lap time plus the delay
its violations in the follower's wake are priced at (:func:`lapmodel.nash.plans.arrival_delay`);
``leader_plan_time_s``, ``leader_delay_s`` and the delay's parts (``leader_overrun``, the energy
over its budget; ``leader_excess_time_s``, the time at its nodes times their relative force
excess; ``leader_dtde_s``, the frontier slope the overrun is priced by) keep them apart, with
``follower_delay_s`` for the follower. Rows written before a column existed read it as null."""

OPTIONAL_COLUMNS = frozenset({"solve_cpu_s", "leader_plan_time_s", "leader_delay_s", "leader_overrun",
                              "leader_excess_time_s", "leader_dtde_s", "follower_delay_s"})
"""Columns that files written before them lack: such a file reads them as null (its digest
covers the columns it has)."""

SCHEMA = pa.schema([pa.field(n, t) for n, t in COLUMNS])
GAME_SCHEMA = pa.schema([pa.field(n, t) for n, t in COLUMNS + GAME_COLUMNS])
METHODS = ("ibr", "kkt", "follower", "stackelberg")
"""What a dataset's rows are: Nash equilibria ("ibr", "kkt"), the follower's best response to
the leader's single-car lap ("follower"), or Stackelberg equilibria ("stackelberg")."""
_NAN = float("nan")


def schema_for(method: str) -> pa.Schema:
    """The row schema of a dataset of ``method``: :data:`COLUMNS`, and :data:`GAME_COLUMNS` for
    the Stackelberg rows."""
    return GAME_SCHEMA if method == "stackelberg" else SCHEMA


def failed_row(task: Task, status: str, message: str, iterations: int, solve_time_s: float,
               method: str = "ibr") -> dict[str, Any]:
    """The row of a solve that did not give a result (outputs NaN, game fields empty)."""
    row = {**asdict(task), "status": status, "iterations": int(iterations), "solve_time_s": solve_time_s,
           "message": message}
    for field in schema_for(method):
        row.setdefault(field.name, _NAN if pa.types.is_floating(field.type) else None)
    return row


SolveFn = Callable[[Task], dict[str, Any]]
"""Solves one task and returns its row (every column of :data:`COLUMNS`). Must be picklable
(a module-level function or a frozen dataclass) to run in a process pool or on Ray."""


@dataclass(frozen=True)
class NashSolve:
    """The exact solve of one sample: the two-car lap game (iterated best response), with
    ``method = "follower"`` the follower's best response to the leader's single-car lap
    (:mod:`lapmodel.nash.follower`; no equilibrium, its Nash gap is NaN), or with ``method =
    "stackelberg"`` the leader-follower lap (:mod:`lapmodel.nash.lap_stackelberg`; its row adds
    :data:`GAME_COLUMNS`; ``max_iter`` of ``nash_overrides`` is its IPOPT limit).

    The LapGame is built once per worker process (cached by track, vehicle and ds) and
    reused through ``solve_game(built=...)``; repeat ``r`` starts the follower's guess
    ``START_OFFSETS_M[r]`` to the side instead of the game's default.
    """

    track: str = DEFAULT_TRACK
    vehicle: str = DEFAULT_VEHICLE
    ds: float = 20.0
    method: str = "ibr"
    nash_overrides: tuple[tuple[str, float], ...] = ()
    """Solver options that differ from game.toml's (``NashOptions`` fields), e.g. proximal."""

    def __call__(self, task: Task) -> dict[str, Any]:
        import dataclasses

        from lapmodel.nash.lap_game import solve_game

        track, vehicle, built = built_game(self.track, self.vehicle, float(self.ds))
        if task.repeat:
            params = dataclasses.replace(built.params, follower_offset_m=START_OFFSETS_M[task.repeat])
            built = dataclasses.replace(built, params=params)
        if self.method == "stackelberg":
            return self._stackelberg(task, track, vehicle, built.params)
        t0 = time.perf_counter()
        try:
            options = built.params.nash_options(**dict(self.nash_overrides))
            if self.method == "follower":
                from lapmodel.nash.follower import solve_follower_response

                sol = solve_follower_response(track, vehicle, task.gap_s, task.leader_energy,
                                              task.follower_energy, built=built, options=options)
            else:
                sol = solve_game(track, vehicle, task.gap_s, task.leader_energy, task.follower_energy,
                                 method=self.method, built=built, options=options)
        except RacesimError as exc:
            status = getattr(exc, "status", type(exc).__name__)
            return failed_row(task, f"error: {status}", str(exc)[:300], getattr(exc, "iterations", -1),
                              time.perf_counter() - t0)
        return {**asdict(task), "status": sol.status,
                "lap_time_leader_s": sol.lap_time_s[0], "lap_time_follower_s": sol.lap_time_s[1],
                "energy_used_leader": sol.cars[0].energy_used, "energy_used_follower": sol.cars[1].energy_used,
                "gap_after_s": sol.gap_end_s,
                "free_lap_time_leader_s": sol.free_air[0].lap_time_s,
                "free_lap_time_follower_s": sol.free_air[1].lap_time_s,
                "free_energy_used_leader": sol.free_air[0].energy_used,
                "free_energy_used_follower": sol.free_air[1].energy_used,
                "iterations": int(sol.nash.iterations), "nash_gap_s": float(sol.nash.verification.nash_gap),
                "solve_time_s": time.perf_counter() - t0, "message": ""}

    def _stackelberg(self, task: Task, track: Track, vehicle: VehicleParams, params: Any) -> dict[str, Any]:
        """The sample as a Stackelberg game: the leader (car A, ahead) commits, the follower answers."""
        import dataclasses

        from lapmodel.nash.lap_stackelberg import solve_lap_stackelberg

        overrides = dict(self.nash_overrides)
        if "max_iter" in overrides:
            params = dataclasses.replace(params, max_iter=int(overrides["max_iter"]))
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            s = solve_lap_stackelberg(track, vehicle, task.gap_s, task.leader_energy, task.follower_energy,
                                      params=params).summary()
        except RacesimError as exc:
            status = getattr(exc, "status", type(exc).__name__)
            row = failed_row(task, f"error: {status}", str(exc)[:300], -1, time.perf_counter() - t0, self.method)
            return {**row, "solve_cpu_s": time.process_time() - c0}
        return {**asdict(task), "status": s["status"], "solve_cpu_s": time.process_time() - c0,
                "lap_time_leader_s": s["lap_time_s"][0], "lap_time_follower_s": s["lap_time_s"][1],
                "energy_used_leader": s["energy_used"][0], "energy_used_follower": s["energy_used"][1],
                "gap_after_s": s["gap_end_s"],
                "free_lap_time_leader_s": s["free_air_lap_time_s"][0],
                "free_lap_time_follower_s": s["free_air_lap_time_s"][1],
                "free_energy_used_leader": s["free_air_energy_used"][0],
                "free_energy_used_follower": s["free_air_energy_used"][1],
                "iterations": -1, "nash_gap_s": _NAN, "solve_time_s": time.perf_counter() - t0,
                "message": "" if s["status"] == "solved" else _unverified_reason(s),
                "leader": s["leader"], "order_change": s["order_change"], "commitment": s["commitment"],
                "follower_regret_s": s["follower_regret_s"], "leader_gain_best_s": s["leader_gain_best_s"],
                "follower_violation": s["follower_violation"], "pool_size": s["pool_size"], "rounds": s["rounds"],
                **_delay_columns(s["violations"])}


def race_row(row: dict[str, Any]) -> dict[str, Any] | None:
    """A row as the race takes it: a Stackelberg row's leader on :func:`lapmodel.nash.plans.
    physical_delay` instead of the priced one (its lap time, the gap at the line, the order);
    other rows as they are. None for a solved Stackelberg row built before its delay's parts
    were kept (``leader_plan_time_s`` null): it has to be split or solved again.

    The follower's delay stays priced: its answer keeps its limits to 1e-4 (``status``), so
    that delay is milliseconds at most.
    """
    if "commitment" not in row or row["status"] != "solved":
        return row
    if row.get("leader_plan_time_s") is None:
        return None
    from lapmodel.nash.plans import ENERGY_SLACK, physical_delay

    lap = row["leader_plan_time_s"] + physical_delay(max(0.0, row["leader_overrun"] - ENERGY_SLACK),
                                                     row["leader_excess_time_s"], row["leader_dtde_s"])
    earlier = row["lap_time_leader_s"] - lap  # gap_after_s is t_B - t_A
    gap = row["gap_after_s"] + earlier if row["leader"] == "A" else row["gap_after_s"] - earlier
    return {**row, "lap_time_leader_s": lap, "gap_after_s": gap,
            "order_change": bool(gap < 0.0 if row["leader"] == "A" else gap > 0.0)}


def race_rows(table: pa.Table) -> tuple[pa.Table, int]:
    """:func:`race_row` of every row, and how many solved rows were left out (no delay parts)."""
    if "commitment" not in table.column_names:
        return table, 0
    rows = [race_row(r) for r in table.to_pylist()]
    kept = [r for r in rows if r is not None]
    return pa.Table.from_pylist(kept, schema=table.schema), len(rows) - len(kept)


def split_single_car_row(row: dict[str, Any], slope: Callable[[float], float]) -> dict[str, Any] | None:
    """The delay parts of a solved Stackelberg row built before they were kept, where they
    follow from the row: its leader committed to its single-car lap, so the plan's time is the
    free-air lap's, the overrun is the energy used beyond the budget, and the delay left after
    the overrun's price is the force excess's. ``slope(budget)`` is |dT/dE| of the single-car
    lap, as the game prices the overrun (:func:`single_car_slope`). None for other rows, and
    for rows that have their parts; ``follower_delay_s`` stays null (not in the row)."""
    from lapmodel.nash.plans import ENERGY_PRICE, ENERGY_SLACK, FORCE_PRICE

    if not splittable(row):
        return None
    plan, e_l = row["free_lap_time_leader_s"], row["leader_energy"]
    delay = row["lap_time_leader_s"] - plan
    overrun = max(0.0, row["energy_used_leader"] - e_l)
    dtde = slope(e_l)
    excess = max(0.0, (delay - ENERGY_PRICE * dtde * max(0.0, overrun - ENERGY_SLACK)) / FORCE_PRICE)
    return {**row, "leader_plan_time_s": plan, "leader_delay_s": delay, "leader_overrun": overrun,
            "leader_excess_time_s": excess, "leader_dtde_s": dtde}


def single_car_slope(track: str, vehicle: str, ds: float) -> Callable[[float], float]:
    """|dT/dE| of the single-car lap at a budget, from its solve, as the Stackelberg game takes
    it (:func:`lapmodel.nash.lap_oracle.frontier_slopes`)."""
    from lapmodel.nash.lap_oracle import frontier_slopes
    from lapmodel.ocp import LapOCP
    from lapmodel.ocp_config import OCPConfig

    trk, veh, _ = built_game(track, vehicle, ds)
    config = OCPConfig()
    ocp = LapOCP(trk, veh, config)

    def slope(budget: float) -> float:
        free = ocp.solve(budget)
        return frontier_slopes((free, free), config)[0]

    return slope


def splittable(row: dict[str, Any]) -> bool:
    """A solved Stackelberg row without its delay parts that follow from the row
    (:func:`split_single_car_row`)."""
    return ("commitment" in row and row["status"] == "solved" and row.get("leader_plan_time_s") is None
            and row["commitment"] == "single-car")


def unsplit(row: dict[str, Any]) -> bool:
    """A solved Stackelberg row without its delay parts that do not follow from the row (a
    commitment other than the single-car lap): only a new solve gives them."""
    return ("commitment" in row and row["status"] == "solved" and row.get("leader_plan_time_s") is None
            and row["commitment"] != "single-car")


def _delay_columns(violations: dict[str, dict[str, Any]]) -> dict[str, float]:
    """The leader's lap time in its parts, and the follower's delay (a summary's ``violations``)."""
    lead = violations["leader"]
    return {"leader_plan_time_s": lead["plan_lap_time_s"], "leader_delay_s": lead["delay_s"],
            "leader_overrun": lead["energy_overrun"], "leader_excess_time_s": lead["excess_time_s"],
            "leader_dtde_s": lead["dT_dE_s"], "follower_delay_s": violations["follower"]["delay_s"]}


def _unverified_reason(summary: dict[str, Any]) -> str:
    """Which part of the certificate failed, in one line."""
    return (f"certificate: follower_regret_s {summary['follower_regret_s']:.4g}, leader_gain_best_s "
            f"{summary['leader_gain_best_s']:.4g}, follower_violation {summary['follower_violation']:.3g}")


@functools.lru_cache(maxsize=2)
def built_game(track_name: str, vehicle_name: str, ds: float) -> tuple[Track, VehicleParams, LapGame]:
    """(track, vehicle, LapGame), built once per process: the graph build is the slow part."""
    from lapmodel.nash.lap_game import build_lap_game
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    track, vehicle = load_track(track_name, ds), load_vehicle(vehicle_name)
    return track, vehicle, build_lap_game(track, vehicle)


def dataset_physics_hash(track: str, vehicle: str, ds: float, method: str = "ibr") -> str:
    """The physics hash of a lap dataset: track, car with its slipstream table, ds, the
    game's constants (game.toml), the single-car transcription settings, and whether the
    rows are Nash equilibria ("ibr", "kkt") or follower responses ("follower")."""
    from lapmodel.nash.lap_game import load_game_params
    from lapmodel.ocp import OCPConfig
    from lapmodel.physics import physics_hash
    from lapmodel.track.circuit import load_track
    from lapmodel.vehicle import load_vehicle

    tr = load_track(track, ds)
    return physics_hash(tr, load_vehicle(vehicle), tr.ds, free_air=False,
                        extra={"game": load_game_params(), "ocp": OCPConfig(), "artifact": SCHEMA_NAME,
                               "lap_solution": "nash" if method in ("ibr", "kkt") else method})

"""The lap model: what one lap does to a leader and the car right behind it.

The race asks a :class:`LapModel` for every lap; implementations are the free-air model
(from the lap-time frontier), the neural surrogate of the Nash game, and the exact game.

Conventions (DESIGN.md): energies are fractions of battery capacity; ``gap`` is
``t_follower - t_leader`` at the line (> 0, the follower is behind); a follower's
``gap_change`` is the intended change of that gap over the lap (negative closes up, below
``-gap`` passes).
"""

from __future__ import annotations

import bisect
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from lapmodel.errors import ArtifactError
from lapmodel.files import discard_cached, write_text

if TYPE_CHECKING:
    from lapmodel.frontier import Frontier
    from lapmodel.surrogate.dataset import Task
    from lapmodel.surrogate.model import Surrogate


@dataclass(frozen=True)
class LapOutcome:
    """What one lap did to a leader and the car right behind it."""

    lap_time: tuple[float, float]
    """(leader, follower), seconds."""
    energy_used: tuple[float, float]
    """(leader, follower), fraction of battery capacity."""
    gap_after: float
    """t_follower - t_leader at the next line; < 0: the follower passed."""
    clamped: bool = False
    """An input lay outside the model's domain and was clamped."""


@runtime_checkable
class LapModel(Protocol):
    """What the race needs from a model of one lap."""

    def lap(self, gap: float, leader_energy: float, follower_energy: float) -> LapOutcome:
        """The lap of a leader and the follower ``gap`` seconds behind it."""
        ...

    def follower_energy_for(self, gap: float, leader_energy: float, gap_change: float) -> tuple[float, bool]:
        """The follower's energy budget that achieves ``gap_change``, and whether it clamped."""
        ...

    def free_lap(self, energy: float) -> tuple[float, float]:
        """(lap time s, energy used) of a lap in free air with budget ``energy``."""
        ...


_TABLES = ("_times", "_energies", "_neg_times")
"""FreeAirLapModel's tables, lists of floats (indexed from Python at every car-lap)."""


class FreeAirLapModel:
    """Both cars drive free-air laps: the frontier alone, no slipstream, no contact.

    ``gap_after = gap + t_follower - t_leader``, so a follower passes (``gap_after < 0``)
    only by being faster by more than its gap. The frontier is tabulated once on a dense
    uniform grid and interpolated linearly, because the race asks for a lap at every
    car-lap and a spline evaluation costs more than the rest of the car-lap together; the
    table's error against ``Frontier.lap_time`` is below 1e-6 s for the shipped frontier
    (checked in tests/test_race.py).

    Budgets below the frontier's smallest energy are driven as that energy (a lap cannot
    use less than the slowest solved lap) and flagged as clamped.

    Args:
        frontier: the free-air lap-time frontier of the track and car.
        resolution: grid points of the dense table.
    """

    def __init__(self, frontier: Frontier, resolution: int = 32769) -> None:
        self.frontier = frontier
        self._e_min = frontier.min_energy
        self._e_top = min(frontier.flat_out_energy, float(frontier.energies[-1]))
        self._flat_out = frontier.flat_out_energy
        grid, times = frontier.lap_times_on_grid(resolution)
        self._step = (self._e_top - self._e_min) / (resolution - 1)
        self._inv_step = 1.0 / self._step if self._step > 0 else 0.0
        self._times = times.tolist()  # one spline call, same values
        self._energies = grid.tolist()
        self._t_slowest = self._times[0]
        self._t_fastest = self._times[-1]
        # bisect needs ascending keys: lap times fall with energy, so search their negatives
        self._neg_times = [-t for t in self._times]

    def __getstate__(self) -> dict:
        # The model travels to worker processes: its tables pickle as arrays (bytes, many
        # times faster than lists of floats) and become the same lists again on arrival.
        state = self.__dict__.copy()
        for k in _TABLES:
            state[k] = np.asarray(state[k])
        return state

    def __setstate__(self, state: dict) -> None:
        for k in _TABLES:
            state[k] = state[k].tolist()
        self.__dict__.update(state)

    def _lap_time(self, e: float) -> float:
        if e >= self._e_top:
            return self._t_fastest
        x = (e - self._e_min) * self._inv_step
        i = int(x)
        w = x - i
        times = self._times
        return times[i] + (times[i + 1] - times[i]) * w if w > 0.0 else times[i]

    def free_lap(self, energy: float) -> tuple[float, float]:
        """(lap time s, energy used) of a free-air lap with budget ``energy``."""
        e = energy if energy > self._e_min else self._e_min
        return self._lap_time(e), (e if e < self._flat_out else self._flat_out)

    def lap(self, gap: float, leader_energy: float, follower_energy: float) -> LapOutcome:
        """Two free-air laps; ``gap_after = gap + t_follower - t_leader``."""
        t_l, u_l = self.free_lap(leader_energy)
        t_f, u_f = self.free_lap(follower_energy)
        clamped = leader_energy < self._e_min or follower_energy < self._e_min
        return LapOutcome((t_l, t_f), (u_l, u_f), gap + t_f - t_l, clamped)

    def follower_energy_for(self, gap: float, leader_energy: float, gap_change: float) -> tuple[float, bool]:
        """The budget whose free-air lap is ``gap_change`` slower than the leader's.

        Clamped to [frontier.min_energy, flat_out_energy] when the target is out of reach.
        """
        target = self._lap_time(max(leader_energy, self._e_min)) + gap_change
        if target <= self._t_fastest:
            return self._flat_out, target < self._t_fastest
        if target >= self._t_slowest:
            return self._e_min, target > self._t_slowest
        return self.energy_for_time(target), False

    def energy_for_time(self, lap_time: float) -> float:
        """The budget of the free-air lap of ``lap_time`` s, inside the table's range."""
        if lap_time <= self._t_fastest:
            return self._e_top
        if lap_time >= self._t_slowest:
            return self._e_min
        j = bisect.bisect_left(self._neg_times, -lap_time)  # first grid point at least as fast
        t_hi, t_lo = self._times[j - 1], self._times[j]   # t_hi > lap_time >= t_lo
        w = (t_hi - lap_time) / (t_hi - t_lo)
        return self._energies[j - 1] + w * self._step


# --------------------------------------------------------------------------- learnt and exact
# The surrogate and the exact Nash lap model. Both add the interaction (a residual against
# two free-air laps) to the race's own free-air frontier, so the three models agree far
# apart and differ only in how they treat two cars close together.

INVERSION_TOL = 1e-6
"""The root-find's tolerance on the follower's budget, fraction of battery capacity."""
INVERSION_SHIFTS_S = (0.0, 0.5, 1.0)
"""The inversion's first guesses: the budgets whose free-air laps are these many seconds
slower than the target asks. A close follower's slipstream gain (up to about a second
where it starts to pass) lies within them, so the root usually lies between two guesses."""
_MAX_STEPS = 60
"""Steps before the inversion stops refining (a bound, not a tolerance: the steps converge
superlinearly and keep a bracket, and the shipped model needs at most a dozen)."""


class SurrogateLapModel:
    """The neural surrogate of the Nash lap (:mod:`lapmodel.surrogate.model`) on a frontier.

    ``lap`` adds the surrogate's residuals to the free-air laps of ``frontier``. Inputs
    outside the trained domain are clamped into it for the residual (the free-air part
    stays exact) and flagged; a gap beyond the domain's largest (past the interaction
    horizon) is a free-air lap, not flagged. ``follower_energy_for`` inverts the model by a
    bracketed root-find on the predicted gap change (a handful of network rows). A surrogate in
    two parts answers each lap on the branch of the order its classifier predicts, and the
    inversion follows the jump where that order changes (:func:`lapmodel.surrogate.kernels.invert`).

    Args:
        frontier: the race's free-air frontier.
        surrogate: the trained network (``lapmodel.surrogate.model.load_surrogate()``).
        candidates: budgets of :meth:`gap_changes`, the sweep that checks monotonicity.
    """

    def __init__(self, frontier: Frontier, surrogate: Surrogate, candidates: int = 97) -> None:
        self.free = FreeAirLapModel(frontier)
        self.surrogate = surrogate
        self._lo = [float(v) for v in surrogate.x_lo]
        self._hi = [float(v) for v in surrogate.x_hi]
        self._dt_lo, self._dt_hi = surrogate.dt_free_s
        self._e_grid = np.asarray(self.free._energies)
        self._t_grid = np.asarray(self.free._times)
        self._neg_t_grid = -self._t_grid  # lap times fall with energy: ascending for np.interp
        self._cand = np.linspace(self._lo[2], self._hi[2], candidates)
        self._cand_t = np.interp(self._cand, self._e_grid, self._t_grid)
        self._x = np.empty((candidates, 3))
        """The sweep's network inputs, a row per candidate (rewritten by every sweep)."""
        from lapmodel.surrogate import kernels

        self._attach_kernels()
        layers = kernels.pack_layers(surrogate._aug)
        classifier = kernels.pack_layers(surrogate._clf_aug)
        free = self.free
        table = (free._e_min, free._inv_step, free._e_top, free._t_fastest, free._t_slowest, free._step)
        scalars = kernels.constants(table, (self._dt_lo, self._dt_hi), np.asarray(self._lo),
                                      np.asarray(self._hi), INVERSION_TOL, _MAX_STEPS, free._flat_out)
        frontier_table = (self._t_grid, -self._t_grid, self._e_grid)
        scratch = kernels.scratch_for(layers[1], classifier[1], points=2 + len(INVERSION_SHIFTS_S))
        self._invert_args = (scalars, np.asarray(INVERSION_SHIFTS_S, dtype=float), *frontier_table, *layers,
                             *classifier, scratch)
        """The compiled inversion's arguments after the target's: its scalars, the guesses'
        shifts, the frontier's table (times, negated times, budgets), the folded regressor and
        classifier (no layers in one part) and the scratch rows."""
        self._lap_args = (scalars, *frontier_table, *layers, *classifier, scratch)
        """The compiled pair lap's arguments after the budgets: the same without the shifts,
        and the scratch rows."""

    def _attach_kernels(self) -> None:
        # numba loads only where a surrogate races. A pickled dispatcher arrives as a new one
        # that compiles again (seconds, in every worker process), not one that reads numba's
        # cache: the kernels travel by name (__getstate__) and are looked up on arrival.
        from lapmodel.surrogate import kernels

        self._invert, self._pair_lap = kernels.invert, kernels.pair_lap

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        del state["_invert"], state["_pair_lap"]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._attach_kernels()

    def free_lap(self, energy: float) -> tuple[float, float]:
        """(lap time s, energy used) of a free-air lap with budget ``energy``."""
        return self.free.free_lap(energy)

    def _candidates_in_domain(self, t_lead: float) -> np.ndarray:
        """The candidate budgets moved inside the design's band of free-air time differences."""
        t_in = np.clip(self._cand_t, t_lead + self._dt_lo, t_lead + self._dt_hi)
        return np.interp(-t_in, self._neg_t_grid, self._e_grid)

    def lap(self, gap: float, leader_energy: float, follower_energy: float) -> LapOutcome:
        """The pair's lap: free-air laps plus the surrogate's interaction residuals."""
        if gap > self._hi[0]:
            return self.free.lap(gap, leader_energy, follower_energy)
        t_l, t_f, u_l, u_f, clamped = self._pair_lap(gap, leader_energy, follower_energy, *self._lap_args)
        return LapOutcome((t_l, t_f), (u_l, u_f), gap + t_f - t_l, clamped)

    def gap_changes(self, gap: float, leader_energy: float) -> tuple[np.ndarray, np.ndarray]:
        """(candidate budgets, raw predicted gap change per budget): one batched call."""
        x, t_lead = self._inputs(gap, leader_energy)
        return self._cand, self._changes(x, t_lead, 0, x.shape[0])

    def _inputs(self, gap: float, leader_energy: float) -> tuple[np.ndarray, float]:
        """The network's inputs for every candidate budget (rows), and the leader's free lap."""
        g = min(max(gap, self._lo[0]), self._hi[0])
        e_l = min(max(leader_energy, self._lo[1]), self._hi[1])
        t_lead = self.free._lap_time(max(leader_energy, self.free._e_min))
        x = self._x
        x[:, 0] = g
        x[:, 1] = e_l
        x[:, 2] = self._candidates_in_domain(self.free._lap_time(max(e_l, self.free._e_min)))
        return x, t_lead

    def _changes(self, x: np.ndarray, t_lead: float, lo: int, hi: int) -> np.ndarray:
        """The raw predicted gap change of candidates ``lo:hi``."""
        r = self.surrogate.residuals(x[lo:hi])
        t_l = t_lead + r[:, 0]
        return self._cand_t[lo:hi] + r[:, 1] - t_l

    def follower_energy_for(self, gap: float, leader_energy: float, gap_change: float) -> tuple[float, bool]:
        """The follower budget whose predicted gap change is ``gap_change`` (clamped to reach).

        A bracketed root-find on the predicted change, which falls with the follower's budget
        (the training's monotonicity penalty; ``racesim lapmodel validate`` counts the
        exceptions), compiled as one call (:func:`lapmodel.surrogate.kernels.invert`). The
        domain's two ends and the guesses of :data:`INVERSION_SHIFTS_S`, from the second
        smallest up, until the first whose change is at or below the target closes the bracket
        (the smallest budget only where the second already reaches it); then Anderson-Björck
        steps (regula falsi that scales down an end kept twice) until the distance to the
        root, estimated from the slope through the last two evaluations, or the bracket is at
        most :data:`INVERSION_TOL`: about six network rows a call. A target at or above the
        smallest budget's change gives that budget, one below every evaluated change the
        largest; both are flagged when the target lies strictly beyond.
        ``lapmodel.surrogate.check.inversion_check`` compares the answer with the exact root
        of the prediction and with a grid of candidates.
        """
        if gap > self._hi[0]:
            return self.free.follower_energy_for(gap, leader_energy, gap_change)
        e, flag = self._invert(gap, leader_energy, gap_change, *self._invert_args)
        return e, flag == 1


CACHE_PHYSICS = "physics.json"
"""The file of an exact lap model's cache directory that names the physics of its laps."""


def check_cache_physics(cache_dir: Path, physics_hash: str) -> None:
    """Refuse a cache directory of laps solved with other physics; mark a new one.

    Raises:
        InputError: ``physics.json`` names another hash (one line naming the file).
    """
    import json

    from lapmodel.errors import InputError

    marker = cache_dir / CACHE_PHYSICS
    if marker.is_file():
        try:
            held = json.loads(marker.read_text(encoding="utf-8")).get("physics_hash")
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError) as exc:
            discard_cached(marker, f"cannot read it ({exc})")
        else:
            if held == physics_hash:
                return
            raise InputError(f"{marker}: physics_hash: the cache holds laps solved with other physics "
                             f"({str(held)[:12]} vs {physics_hash[:12]}); name another cache directory")
    write_text(json.dumps({"physics_hash": physics_hash}) + "\n", marker)


class NashLapModel:
    """The exact lap model: each interacting lap solved as the Nash game, cached on disk.

    A pair closer than ``gap_max`` is solved by ``solve`` (a :class:`lapmodel.surrogate.dataset.NashSolve`)
    at its inputs rounded to ``decimals`` (gap s, leader budget, follower budget); the
    result is the game's residual against its own free-air laps added to ``frontier``'s,
    exactly as the surrogate does, so the two differ only in the residual. Solved (and
    failed) laps are kept as one JSON file per rounded input in ``cache_dir``. A solve that
    fails raises :class:`~lapmodel.errors.SolveError`, or, with ``fallback``, takes that
    model's lap flagged as clamped and is counted in ``failures``. Gaps below ``gap_min``
    are solved at ``gap_min`` and flagged. Budgets for a gap-change target come from
    ``inverse`` (the surrogate, or free air): inverting exact solves would cost dozens.

    With ``physics_hash`` (the solves' :func:`lapmodel.surrogate.dataset.dataset_physics_hash`),
    the cache directory holds it in ``physics.json``, and a directory that holds another
    hash is refused (its laps were solved with other physics).
    """

    def __init__(self, frontier: Frontier, solve: Callable[[Task], dict[str, Any]],
                 cache_dir: str | Path, *, gap_min: float = 0.15,
                 gap_max: float = 2.5, inverse: LapModel | None = None,
                 fallback: LapModel | None = None, decimals: tuple[int, int, int] = (3, 4, 4),
                 physics_hash: str | None = None) -> None:
        self.free = FreeAirLapModel(frontier)
        self.solve = solve
        self.cache_dir = Path(cache_dir)
        self.gap_min, self.gap_max = gap_min, gap_max
        self.inverse = inverse or self.free
        self.fallback = fallback
        self.decimals = decimals
        self.solves = self.hits = self.failures = 0
        self.physics_hash = physics_hash
        if physics_hash is not None:
            check_cache_physics(self.cache_dir, physics_hash)

    def use_cache(self, cache_dir: str | Path) -> None:
        """Keep the solved laps in ``cache_dir`` instead (checked as at construction)."""
        self.cache_dir = Path(cache_dir)
        if self.physics_hash is not None:
            check_cache_physics(self.cache_dir, self.physics_hash)

    def cache_path(self, gap: float, leader_energy: float, follower_energy: float) -> Path:
        """The cache file of a lap at these inputs, rounded to :attr:`decimals`."""
        d = self.decimals
        return self.cache_dir / f"lap_{gap:.{d[0]}f}_{leader_energy:.{d[1]}f}_{follower_energy:.{d[2]}f}.json"

    def free_lap(self, energy: float) -> tuple[float, float]:
        """(lap time s, energy used) of a free-air lap with budget ``energy``."""
        return self.free.free_lap(energy)

    def follower_energy_for(self, gap: float, leader_energy: float, gap_change: float) -> tuple[float, bool]:
        """The budget for a gap-change target, from ``inverse``."""
        return self.inverse.follower_energy_for(gap, leader_energy, gap_change)

    def _row(self, gap: float, e_l: float, e_f: float) -> dict:
        import json

        from lapmodel.digest import DIGEST_KEY, stamp
        from lapmodel.digest import check as check_digest
        from lapmodel.surrogate.dataset import Task

        path = self.cache_path(gap, e_l, e_f)
        if path.is_file():
            try:
                row = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                row = f"cannot read it ({exc})"
            if isinstance(row, dict) and DIGEST_KEY in row:
                try:
                    check_digest(row, str(path))
                except ArtifactError as exc:  # edited or damaged: a cache entry is solved again, never raced
                    row = str(exc).removeprefix(f"{path}: ")
                else:
                    self.hits += 1
                    return {k: v for k, v in row.items() if k != DIGEST_KEY}
            discard_cached(path, row if isinstance(row, str) else "not a cached lap (no digest)")
        row = self.solve(Task(-1, 0, "race", gap, e_l, e_f))
        self.solves += 1
        write_text(json.dumps(stamp(row)), path)
        return row

    def lap(self, gap: float, leader_energy: float, follower_energy: float) -> LapOutcome:
        """The pair's lap from the exact game (cached), on the frontier's free-air laps."""
        from lapmodel.errors import SolveError
        from lapmodel.surrogate.dataset import race_row

        if gap > self.gap_max:
            return self.free.lap(gap, leader_energy, follower_energy)
        g = max(gap, self.gap_min)
        d = self.decimals
        key = (round(g, d[0]), round(leader_energy, d[1]), round(follower_energy, d[2]))
        row = race_row(self._row(*key))
        if row is None:  # cached before the leader's delay was kept in its parts: solve it again
            discard_cached(self.cache_path(*key), "a Stackelberg lap without its leader's delay parts")
            row = race_row(self._row(*key))
            if row is None:
                raise ArtifactError(f"{self.cache_path(*key)}: the solve gave no leader's delay parts")
        if row["status"] != "solved":
            self.failures += 1
            if self.fallback is None:
                raise SolveError(f"nash lap model: the lap at gap {g:.3f} s, budgets {leader_energy:.4f} "
                                 f"/ {follower_energy:.4f} did not solve ({row.get('message', '')})",
                                 str(row["status"]), int(row.get("iterations", -1)))
            out = self.fallback.lap(gap, leader_energy, follower_energy)
            return LapOutcome(out.lap_time, out.energy_used, out.gap_after, True)
        t_l, u_l = self.free.free_lap(leader_energy)
        t_f, u_f = self.free.free_lap(follower_energy)
        t_l += row["lap_time_leader_s"] - row["free_lap_time_leader_s"]
        t_f += row["lap_time_follower_s"] - row["free_lap_time_follower_s"]
        u_l = min(max(u_l + row["energy_used_leader"] - row["free_energy_used_leader"], 0.0), leader_energy)
        u_f = min(max(u_f + row["energy_used_follower"] - row["free_energy_used_follower"], 0.0), follower_energy)
        return LapOutcome((t_l, t_f), (u_l, u_f), gap + t_f - t_l, g != gap)

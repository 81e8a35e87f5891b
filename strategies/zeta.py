"""ζ: the single-car minimum-time race strategy, by dynamic programming over laps and SoC.

The paper (de Vries et al., eq. 9, Sec. IV "Actions") uses as its reference the
single-agent minimum-time solution of van Kampen et al.:

    [Ê_charge(k), Ê_pit(k), t̂_rem(k)] = ζ(E_b(k), N_laps - k)

We compute it here by backward dynamic programming over ``n`` laps remaining and a grid of
states of charge ``soc`` (step ``h``), with the free-air lap-time frontier ``T(e)``, the
pit-lane loss ``L_pit``, the exact charge time of the curve and a battery reserve ``r``:

    V(soc, 0) = 0                       for soc >= r (else infeasible)
    W(soc, n) = min_e [ T(e) + V(soc - e, n - 1) ]               (stay out this lap)
    P(soc, n) = min_{s' > soc} [ L_pit + t_ch(soc, s') + W(s', n) ]  (pit now, charge to s')
    V(soc, n) = P(soc, n) if soc < θ_n else W(soc, n)

Order within a pit lap: the car pits at the lap start (charging at the SoC it arrived with)
and then drives the lap, so a pit lap costs ``L_pit + t_ch + T(e)``. Any number of stops
follows from the recursion. ``θ_n`` is the pit threshold: the single SoC cut that best
reproduces the pointwise choice ``P < W`` (exactly it when that choice is monotone, which
we check and record); the value ``V`` is that of the threshold rule itself, so ζ predicts
what the race, which applies the rule "pit if energy < threshold", will do.

Budgets ``e`` lie on the SoC grid (multiples of ``h``) within the race's *leader* bounds
``[ΔE_min, ΔE_max]`` (eq. 8) intersected with the frontier's domain ``[min_energy,
flat_out]``: a car following ζ must be able to drive the plan as a leader. Because
``t_ch(a, b) = F(b) - F(a) + overhead`` with ``F`` the charge time from empty, the pit
minimisation is a suffix minimum of ``F + W`` and costs O(grid) per lap
(:mod:`strategies.zeta_dp`).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from lapmodel.errors import InputError
from strategies.base import Decision, Observation, one_update_init
from strategies.zeta_dp import best_cut, pit_now, stay_out, threshold_soc

if TYPE_CHECKING:
    from lapmodel.charger import ChargeCurve
    from lapmodel.frontier import Frontier
    from strategies.base import CarInfo, RaceInfo

DEFAULT_SOC_STEP = 0.0005
"""SoC grid step (fraction of capacity); budgets and charges are multiples of it."""
_CACHE_SIZE = 8
_SNAP = 1e-7  # grid positions this close to a grid point are that point (float drift)
# Lap ends stay at least this far above the reserve: a plan that ends a stint exactly on
# it would, after float round-off of the summed budgets, fall an ulp below it, where the
# race retires the car. On a grid through the reserve this costs one grid step per stint.
_RESERVE_GUARD = 1e-9


@one_update_init  # one is made at every car-lap
@dataclass(frozen=True)
class ZetaRef:
    """ζ's reference at one lap start.

    Attributes:
        energy: budget for the lap that starts now (after charging, if ``pit_now``).
        pit_threshold: pit at this lap start if the SoC is below this.
        charge: SoC to add if pitting now (fraction of capacity).
        time_remaining: minimum time to finish from here, seconds.
        pit_now: whether ζ pits at this lap start (SoC below the threshold).
    """

    energy: float
    pit_threshold: float
    charge: float
    time_remaining: float
    pit_now: bool



_FINISHED = ZetaRef(0.0, 0.0, 0.0, 0.0, False)


@dataclass(frozen=True)
class ZetaPlan:
    """ζ's plan rolled forward lap by lap with exact frontier and charge times.

    Attributes:
        budgets: energy budget of each lap, in order.
        pit_laps: 0-based indices of the laps that start with a pit stop.
        charges: SoC added at each of those stops.
        total_time: sum of the exact lap, pit-lane and charge times, seconds.
        predicted_time: ζ's ``time_remaining`` at the start, seconds.
        final_soc: SoC at the finish.
        min_soc: lowest SoC at any lap end.
    """

    budgets: tuple[float, ...]
    pit_laps: tuple[int, ...]
    charges: tuple[float, ...]
    total_time: float
    predicted_time: float
    final_soc: float
    min_soc: float


class ZetaTable:
    """The tabulated ζ for one race: value, budgets, pit targets and thresholds.

    Build with :meth:`for_race` (cached in-process) or :meth:`build`; query with
    :meth:`reference`, which costs a few microseconds.

    Attributes:
        value: V[n, i], minimum time with n laps left from a lap start at SoC i*h, seconds.
        energy: [n, i], the best budget of the next lap when staying out.
        target: [n, i], the SoC to charge to if pitting now.
        threshold: [n], the pit threshold θ_n.
        regret: [n], the largest one-lap loss of the threshold rule against the pointwise
            choice (0: the choice is a threshold).
        budgets: the budgets the DP chooses from.

    >>> import numpy as np
    >>> from lapmodel.frontier import Frontier
    >>> from lapmodel.charger import ChargeCurve
    >>> e = np.linspace(0.03, 0.12, 10)
    >>> f = Frontier(e, 100 + 12 * ((0.12 - e) / 0.09) ** 2, 0.12, 100.0, 17.0, "doc")
    >>> z = ZetaTable.build(f, ChargeCurve(), 17.0, laps=5, energy_bounds=(0.03, 0.12))
    >>> z.reference(1.0, 5).pit_now   # five laps from full: no stop needed
    False
    """

    def __init__(self, frontier: Frontier, charge_curve: ChargeCurve, pit_loss_s: float,
                 laps: int, budgets: np.ndarray, reserve: float, soc_step: float,
                 value: np.ndarray, energy: np.ndarray, target: np.ndarray,
                 threshold: np.ndarray, regret: np.ndarray) -> None:
        self.frontier, self.charge_curve = frontier, charge_curve
        self.pit_loss_s, self.laps, self.budgets = float(pit_loss_s), int(laps), budgets
        self.reserve, self.soc_step = float(reserve), float(soc_step)
        self.value, self.energy, self.target = value, energy, target
        self.threshold, self.regret = threshold, regret
        self._n_grid = value.shape[1] - 1
        self._inv_h = 1.0 / self.soc_step
        # Lists index faster than arrays from Python; reference() runs at every car-lap.
        self._v, self._e = value.tolist(), energy.tolist()
        self._t, self._thr = target.tolist(), threshold.tolist()
        self._e_smallest = float(budgets[0])

    def __getstate__(self) -> dict:
        # A table travels to worker processes: without the list copies of its arrays it
        # pickles as bytes, many times faster; they are made again on arrival.
        return {k: v for k, v in self.__dict__.items() if k not in ("_v", "_e", "_t", "_thr")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._v, self._e = self.value.tolist(), self.energy.tolist()
        self._t, self._thr = self.target.tolist(), self.threshold.tolist()

    # ------------------------------------------------------------------ construction
    @classmethod
    def for_race(cls, race: RaceInfo, soc_step: float = DEFAULT_SOC_STEP) -> ZetaTable:
        """The table for ``race``, built once per physics, charger, pit loss, laps, bounds, reserve.

        Raises:
            InputError: the bounds leave no budget, or a lap cannot be driven even from full.
        """
        key = _cache_key(race, soc_step)
        table = _CACHE.get(key)
        if table is None:
            table = cls.build(race.frontier, race.charge_curve, race.pit_loss_s, race.laps,
                              race.energy_bounds, race.battery_reserve, soc_step)
            _CACHE[key] = table
            if len(_CACHE) > _CACHE_SIZE:
                _CACHE.popitem(last=False)
        else:
            _CACHE.move_to_end(key)
        return table

    @classmethod
    def build(cls, frontier: Frontier, charge_curve: ChargeCurve, pit_loss_s: float, laps: int,
              energy_bounds: tuple[float, float], reserve: float = 0.0,
              soc_step: float = DEFAULT_SOC_STEP) -> ZetaTable:
        """Solve the DP (module docstring) for ``laps`` laps, uncached.

        Raises:
            InputError: a parameter is out of range, the bounds leave no budget, or a lap
                cannot be driven even from a full battery.
        """
        n_grid = _grid_size(soc_step)
        if laps < 1:
            raise InputError(f"zeta: race.laps must be >= 1, got {laps!r}")
        if not 0.0 <= reserve < 1.0:
            raise InputError(f"zeta: race.battery_reserve must lie in [0, 1), got {reserve!r}")
        if pit_loss_s < 0 or not math.isfinite(pit_loss_s):
            raise InputError(f"zeta: race.pit_loss_s must be >= 0, got {pit_loss_s!r}")
        k_budgets = _budget_indices(frontier, energy_bounds, soc_step)
        budgets = k_budgets * soc_step
        lap_times = frontier.lap_times_at(budgets)
        soc = np.arange(n_grid + 1) * soc_step
        i_reserve = math.ceil((reserve + _RESERVE_GUARD) / soc_step)
        if k_budgets[0] > n_grid - i_reserve:
            raise InputError(f"zeta: even from a full battery a lap of {budgets[0]:.4f} would go "
                             f"below race.battery_reserve={reserve!r}")
        # F[i]: charge time from empty to soc_i without the per-stop overhead.
        overhead = charge_curve.charger.overhead_s
        f_charge = np.array([0.0] + [charge_curve.time_to_charge(0.0, s) - overhead for s in soc[1:]])

        value = np.empty((laps + 1, n_grid + 1))
        energy = np.full((laps + 1, n_grid + 1), np.nan)
        target = np.full((laps + 1, n_grid + 1), np.nan)
        threshold = np.zeros(laps + 1)
        regret = np.zeros(laps + 1)
        below_reserve = np.arange(n_grid + 1) < i_reserve
        value[0] = np.where(below_reserve, np.inf, 0.0)
        for n in range(1, laps + 1):
            # A lap may never end below the reserve, whatever pitting could do next.
            v_end = np.where(below_reserve, np.inf, value[n - 1])
            w, e_best = stay_out(v_end, k_budgets, lap_times)
            p, j_best = pit_now(w, f_charge, pit_loss_s + overhead)
            cut, regret[n] = best_cut(p, w)
            value[n] = np.where(np.arange(n_grid + 1) < cut, p, w)
            energy[n] = np.where(np.isfinite(w), budgets[e_best], np.nan)
            target[n] = np.where(j_best >= 0, soc[np.maximum(j_best, 0)], 1.0)
            threshold[n] = threshold_soc(cut, p, w, soc_step)
        # Where staying out is infeasible the smallest budget is the only hope (used only
        # when interpolating next to the threshold).
        energy = np.where(np.isnan(energy), budgets[0], energy)
        energy[0] = 0.0
        target[0] = 0.0
        return cls(frontier, charge_curve, pit_loss_s, laps, budgets, reserve, soc_step,
                   value, energy, target, threshold, regret)

    # ------------------------------------------------------------------ queries
    def reference(self, soc: float, laps_remaining: int) -> ZetaRef:
        """ζ at a lap start with ``soc`` in the battery and ``laps_remaining`` to go.

        Table values are interpolated linearly between SoC grid points.

        Raises:
            InputError: ``soc`` is NaN, or ``laps_remaining`` is negative or beyond the
                tabulated race.
        """
        n = laps_remaining
        if n == 0:
            return _FINISHED
        if not 0 < n <= self.laps:
            raise InputError(f"zeta: laps_remaining must lie in [0, {self.laps}], got {n!r}")
        if soc.__class__ is not float:
            soc = float(soc)
        if not soc == soc:  # NaN; round-off just outside [0, 1] is clipped below
            raise InputError(f"zeta: state of charge must be a number, got {soc!r}")
        # Runs at every car-lap: min/max, _locate and _lerp written out, the same arithmetic.
        if soc < 0.0:
            soc = 0.0
        elif soc > 1.0:
            soc = 1.0
        thr = self._thr[n]
        pit = soc < thr
        i0, w = self._locate(soc)
        v = self._v[n]
        time_remaining = v[i0] if w == 0.0 else v[i0] * (1.0 - w) + v[i0 + 1] * w
        t = self._t[n]
        full = t[i0] if w == 0.0 else t[i0] * (1.0 - w) + t[i0 + 1] * w
        charge = (full if full < 1.0 else 1.0) - soc
        if not charge > 0.0:
            charge = 0.0
        if pit:
            after = soc + charge
            i0, w = self._locate(after)
        else:
            after = soc
        row = self._e[n]
        e = row[i0] if w == 0.0 else row[i0] * (1.0 - w) + row[i0 + 1] * w
        # Never plan below the reserve (the grid guarantees it at grid points).
        cap = after - self.reserve - _RESERVE_GUARD
        if cap < e:
            e = cap
        if self._e_smallest > e:
            e = self._e_smallest
        return ZetaRef(e, thr, charge, time_remaining, pit)

    def plan(self, soc: float, laps: int) -> ZetaPlan:
        """Roll ζ forward from ``soc`` over ``laps`` laps with exact lap and charge times."""
        predicted = self.reference(soc, laps).time_remaining
        budgets: list[float] = []
        pit_laps: list[int] = []
        charges: list[float] = []
        total, min_soc = 0.0, soc
        for k in range(laps):
            ref = self.reference(soc, laps - k)
            if ref.pit_now:
                after = min(1.0, soc + ref.charge)
                total += self.pit_loss_s + self.charge_curve.time_to_charge(soc, after)
                pit_laps.append(k)
                charges.append(after - soc)
                soc = after
            total += self.frontier.lap_time(ref.energy)
            soc -= self.frontier.energy_used(ref.energy)
            budgets.append(ref.energy)
            min_soc = min(min_soc, soc)
        return ZetaPlan(tuple(budgets), tuple(pit_laps), tuple(charges), total, predicted,
                        soc, min_soc)

    def _locate(self, soc: float) -> tuple[int, float]:
        x = soc * self._inv_h
        i0 = int(x)
        w = x - i0
        if w > 1.0 - _SNAP:
            i0, w = i0 + 1, 0.0
        elif w < _SNAP:
            w = 0.0
        if i0 >= self._n_grid:
            return self._n_grid, 0.0
        return i0, w


# ---------------------------------------------------------------------- helpers
def _lerp(row: list[float], i0: int, w: float) -> float:
    if w == 0.0:
        return row[i0]
    return row[i0] * (1.0 - w) + row[i0 + 1] * w


def _grid_size(soc_step: float) -> int:
    if not 0 < soc_step <= 0.05:
        raise InputError(f"zeta: soc_step must lie in (0, 0.05], got {soc_step!r}")
    n = round(1.0 / soc_step)
    if abs(n * soc_step - 1.0) > 1e-9:
        raise InputError(f"zeta: soc_step must divide 1 exactly, got {soc_step!r}")
    return n


def _budget_indices(frontier: Frontier, bounds: tuple[float, float], h: float) -> np.ndarray:
    """Grid multiples of h inside the leader bounds and the frontier's domain."""
    lo_b, hi_b = bounds
    if not 0.0 <= lo_b <= hi_b <= 1.0:
        raise InputError(f"zeta: race.energy_bounds must satisfy 0 <= min <= max <= 1, got {bounds!r}")
    lo = max(lo_b, frontier.min_energy)
    hi = min(hi_b, frontier.flat_out_energy, float(frontier.energies[-1]))
    k_lo, k_hi = math.ceil(lo / h - _SNAP), math.floor(hi / h + _SNAP)
    if k_hi < k_lo or k_lo < 1:
        raise InputError(f"zeta: race.energy_bounds {bounds!r} leave no budget on the frontier's "
                         f"domain [{frontier.min_energy:.4f}, {frontier.flat_out_energy:.4f}]")
    return np.arange(k_lo, k_hi + 1)


_CACHE: OrderedDict[tuple, ZetaTable] = OrderedDict()


def _cache_key(race: RaceInfo, soc_step: float) -> tuple:
    f = race.frontier
    return (f.physics_hash, f.energies.tobytes(), f.lap_times.tobytes(), f.flat_out_energy,
            f.flat_out_lap_time, race.charge_curve, float(race.pit_loss_s), int(race.laps),
            tuple(float(b) for b in race.energy_bounds), float(race.battery_reserve),
            float(soc_step))


# ---------------------------------------------------------------------- the strategy
class ZetaStrategy:
    """Follow ζ: its budget whether leading or following, its pit threshold and charge.

    The race puts ζ's reference in the observation (``ref_energy``, ``ref_pit_threshold``,
    ``ref_charge``) and applies the pit rule of eqs. 10-11 with zero deviations; this
    strategy adds nothing to it.
    """

    name = "zeta"

    def reset(self, car: CarInfo, race: RaceInfo, rng: np.random.Generator) -> None:
        """Nothing to prepare: ζ needs only what the observation carries."""

    def decide(self, obs: Observation) -> Decision:
        """ζ's budget for this lap, deltas zero."""
        return Decision(obs.ref_energy)  # the energy, positionally (a keyword costs as much again)

"""The one mapping between the race and a policy network: Observation <-> vector, action -> Decision.

The environment (racesim.rl.env) and the trained-policy strategy (strategies.ppo.policy)
both use :class:`Codec`, so a policy sees in a race exactly what it saw in training.

Observation vector (9 components, each scaled to about [-1, 1]); the first eight are the
paper's O(k) (de Vries et al., Sec. IV "Observations"):

    0  own energy E_b                    2 E_b - 1
    1  Δp                                as is (already in [-1, 1])
    2  t_gap to the nearest rival        sign(g) log(1+|g|) / log(1+gap_log_s), + behind
    3  ζ's pit threshold Ê_pit           2 x - 1
    4  ζ's charge Ê_charge               2 x - 1
    5  laps remaining N - k              2 (N - k) / N - 1
    6  Δn_pits                           clip(Δn / stops_scale, -1, 1)
    7  rival energy estimate Ê_opp       2 x - 1, clipped; 0 when there is no rival
    8  role this lap                     +1 follower (car ahead within the horizon), -1 leader
    9  affordable pace (``Codec.pace``)  2 (p - lo) / (hi - lo) - 1, clipped, with
                                         p = (E_b - reserve) / (N - k)

The role is not in the paper's list; it is added because the first action component means
an energy budget for a leader and a gap change for a follower (below), and the network
should not have to re-derive the horizon test from the gap.

The affordable pace, also not the paper's, is the budget the car could spend on each lap
left without charging again, on the scale of a leader's budget action. A network sees the
energy and the laps left, but the quotient is hard for it near the end, where the laps left
are few: a policy without it drove 6.3-7.1 % laps after its last stop on a charge that
allowed 6.25 %, and stopped again for a splash. Two trainings that observed it did not
learn to beat ζ (docs/rl.md), so it is off unless a training file asks for it. A codec
without ``pace`` observes the first nine components (policies trained before it keep working).

Action vector (3 components in [-1, 1]):

    0  leader: energy budget  lo + (a + 1)/2 (hi - lo)   (the race's bounds, 3-9 %)
       follower: gap-change target  a * gap_change_s     (negative closes up)
    1  deviation from ζ's pit threshold  a * pit_threshold_delta
    2  deviation from ζ's charge amount  a * charge_delta

One component whose meaning depends on the role (rather than two of which the role picks
one) keeps every head trained on every lap. A safety layer keeps the decision drivable
(never a lap planned below the battery reserve): a leader's budget is capped at the usable
energy, a follower that could not afford a flat-out lap gives a budget instead of a target,
and a car that cannot drive even the smallest lap is made to stop and charge enough.

The last-stint rule (``Codec.finish_cap``, ``[actions] finish_cap = true``), not the paper's,
limits what a policy may choose once it is in its last stint: ζ would not stop again from
here (it does not pit now, and its budget is within 10 % of the pace the energy affords to
the finish), and that pace is at least the smallest budget. Then the pit-threshold deviation
cannot call a stop, and a leader's budget is at most that pace; a follower keeps its gap
target. Without it the shipped policy, racing itself, drove its last stint faster than
its charge allowed and stopped for a splash of charge with one or two laps to go; with the
budget capped alone, its threshold deviation (+4 % in the last laps) called that stop
(docs/rl.md, the end game).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from lapmodel.errors import ArtifactError
from strategies.base import Decision, Observation, RaceInfo

OBS_DIM = 9
"""Components of the observation without the affordable pace (:attr:`Codec.obs_dim` has them all)."""
ACT_DIM = 3
OBS_NAMES = ("energy", "rel_position", "gap", "ref_pit_threshold", "ref_charge", "laps_remaining",
             "pit_stops_delta", "rival_energy_estimate", "role", "affordable_pace")
ACT_NAMES = ("energy_or_gap_change", "pit_threshold_delta", "charge_delta")
COLUMN_ROWS = 32
"""From this many rows on, :meth:`Codec.observe_rows` and :meth:`Codec.decisions_of` work a
column at a time (numpy's fixed cost per call is then spread thinner than the rows' loop)."""
LAST_STINT_SHARE = 0.9
"""The last-stint rule applies while ζ's budget is at most the affordable pace over this:
ζ's budgets over its last stint are about equal, so its budget is then near that pace, and
well above it while a stop is still ahead."""
_FORCE = 1e-3  # margin that makes "energy < threshold + delta" hold for sure
_GUARD = 1e-9  # planned lap ends stay this far above the reserve (float round-off)


@dataclass(frozen=True)
class Codec:
    """Scaling of observations and actions for one race.

    Attributes:
        laps: race length.
        energy_bounds: a leader's budget bounds (fractions of capacity).
        reserve: battery reserve (fraction).
        horizon_s: interaction horizon: closer behind than this, the car is a follower.
        flat_out_energy: the largest budget a lap can use (fraction).
        gap_change_s: a follower's largest gap-change target, seconds.
        pit_threshold_delta: largest deviation from ζ's pit threshold (fraction).
        charge_delta: largest deviation from ζ's charge (fraction).
        gap_log_s: the gap whose scaled value is 1, seconds (log scale keeps 0.1 s visible).
        stops_scale: a pit-stop difference of this many reads as 1.
        pace: observe the affordable pace (component 9).
        finish_cap: the last-stint rule (module docstring).
    """

    laps: int
    energy_bounds: tuple[float, float]
    reserve: float
    horizon_s: float
    flat_out_energy: float
    gap_change_s: float = 2.0
    pit_threshold_delta: float = 0.2
    charge_delta: float = 0.3
    gap_log_s: float = 300.0
    stops_scale: float = 3.0
    pace: bool = False
    finish_cap: bool = False

    @property
    def obs_dim(self) -> int:
        """Components of the observation vector."""
        return OBS_DIM + int(self.pace)

    @property
    def obs_names(self) -> tuple[str, ...]:
        """Names of the observation components, in order."""
        return OBS_NAMES[:self.obs_dim]

    @classmethod
    def for_race(cls, race: RaceInfo, **scales: Any) -> Codec:
        """The codec of a race, with the action and observation scales given (or defaults)."""
        lo, hi = race.energy_bounds
        return cls(laps=int(race.laps), energy_bounds=(float(lo), float(hi)),
                   reserve=float(race.battery_reserve), horizon_s=float(race.interaction_horizon_s),
                   flat_out_energy=float(race.frontier.flat_out_energy), **scales)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (for a policy's sidecar)."""
        d = asdict(self)
        d["energy_bounds"] = list(self.energy_bounds)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], source: str) -> Codec:
        """Rebuild from :meth:`to_dict` output.

        Raises:
            ArtifactError: a field is missing or has the wrong type.
        """
        try:
            codec = cls(laps=int(d["laps"]), energy_bounds=(float(d["energy_bounds"][0]),
                                                           float(d["energy_bounds"][1])),
                       **{k: float(d[k]) for k in ("reserve", "horizon_s", "flat_out_energy",
                                                    "gap_change_s", "pit_threshold_delta",
                                                    "charge_delta", "gap_log_s", "stops_scale")},
                        pace=d.get("pace", False), finish_cap=d.get("finish_cap", False))
        except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
            raise ArtifactError(f"{source}: codec: unusable scaling ({type(exc).__name__}: {exc})") from None
        for flag in ("pace", "finish_cap"):
            if not isinstance(getattr(codec, flag), bool):
                raise ArtifactError(f"{source}: codec: {flag}: must be true or false, got {getattr(codec, flag)!r}")
        bad = [k for k, v in asdict(codec).items()
               if k not in ("pace", "finish_cap") and not np.all(np.isfinite(np.asarray(v, dtype=float)))]
        if bad:
            raise ArtifactError(f"{source}: codec: {', '.join(bad)}: must be finite")
        return codec

    def matches(self, race: RaceInfo) -> str | None:
        """Why this codec does not fit ``race`` (laps, bounds, reserve), or None."""
        want = Codec.for_race(race)
        for name in ("laps", "energy_bounds", "reserve"):
            mine, theirs = getattr(self, name), getattr(want, name)
            if mine != theirs:
                return f"{name} {mine!r} != race's {theirs!r}"
        return None

    # ------------------------------------------------------------------ observations
    def following(self, obs: Observation) -> bool:
        """Whether this lap starts within the horizon behind another car."""
        return obs.gap_ahead is not None and obs.gap_ahead <= self.horizon_s

    def observe(self, obs: Observation) -> np.ndarray:
        """The scaled observation vector (float32, shape (obs_dim,))."""
        # Clipped before the cast to float32, not after: the same values, since rounding is
        # monotone and -1, 1 are float32 numbers (and NaN stays NaN either way).
        return np.asarray(self.observe_values(obs), dtype=np.float32)

    def observe_values(self, obs: Observation) -> list[float]:
        """:meth:`observe`'s values clipped to [-1, 1], before the cast to float32 (a batch
        casts its rows at once)."""
        ga, gb = obs.gap_ahead, obs.gap_behind
        if ga is not None and (gb is None or ga <= gb):
            gap = ga  # the nearest rival is ahead: + behind it (observe.py's rule)
        elif gb is not None:
            gap = -gb
        else:
            gap = 0.0
        rival = obs.rival_energy_estimate
        v: tuple[float, ...] = (
            2.0 * obs.energy - 1.0,
            obs.rel_position,
            math.copysign(math.log1p(abs(gap)), gap) / math.log1p(self.gap_log_s),
            2.0 * obs.ref_pit_threshold - 1.0,
            2.0 * obs.ref_charge - 1.0,
            2.0 * obs.laps_remaining / self.laps - 1.0,
            obs.pit_stops_delta / self.stops_scale,
            0.0 if math.isnan(rival) else 2.0 * rival - 1.0,
            1.0 if self.following(obs) else -1.0,
        )
        if self.pace:
            lo, hi = self.energy_bounds
            pace = (obs.energy - self.reserve) / max(obs.laps_remaining, 1)
            v = (*v, 2.0 * (pace - lo) / (hi - lo) - 1.0)
        return [min(max(x, -1.0), 1.0) for x in v]

    def observe_rows(self, observations: Sequence[Observation]) -> np.ndarray:
        """:meth:`observe` of each observation, as float64 rows (n, obs_dim): the same values
        bit for bit, computed a column at a time (a batch of lap starts; a few rows go one by
        one, which is faster below :data:`COLUMN_ROWS`)."""
        n = len(observations)
        if n < COLUMN_ROWS:
            rows = np.asarray([self.observe_values(o) for o in observations], dtype=np.float32)
            return rows.reshape(n, self.obs_dim).astype(np.float64)
        gaps = []
        following = []
        for obs in observations:  # the gap's rule and the horizon test need the Nones
            ga, gb = obs.gap_ahead, obs.gap_behind
            if ga is not None and (gb is None or ga <= gb):
                gap = ga
            elif gb is not None:
                gap = -gb
            else:
                gap = 0.0
            gaps.append(math.copysign(math.log1p(abs(gap)), gap))
            following.append(1.0 if ga is not None and ga <= self.horizon_s else -1.0)
        energy = np.array([o.energy for o in observations], dtype=np.float64)
        remaining = np.array([o.laps_remaining for o in observations], dtype=np.float64)
        rival = np.array([o.rival_energy_estimate for o in observations], dtype=np.float64)
        v = np.empty((self.obs_dim, n))
        v[0] = 2.0 * energy - 1.0
        v[1] = [o.rel_position for o in observations]
        v[2] = np.array(gaps) / math.log1p(self.gap_log_s)
        v[3] = 2.0 * np.array([o.ref_pit_threshold for o in observations], dtype=np.float64) - 1.0
        v[4] = 2.0 * np.array([o.ref_charge for o in observations], dtype=np.float64) - 1.0
        v[5] = 2.0 * remaining / self.laps - 1.0
        v[6] = np.array([o.pit_stops_delta for o in observations], dtype=np.float64) / self.stops_scale
        v[7] = np.where(np.isnan(rival), 0.0, 2.0 * rival - 1.0)
        v[8] = following
        if self.pace:
            lo, hi = self.energy_bounds
            pace = (energy - self.reserve) / np.maximum(remaining, 1.0)
            v[9] = 2.0 * (pace - lo) / (hi - lo) - 1.0
        v = _py_min(_py_max(v, -1.0), 1.0)
        return np.ascontiguousarray(v.T).astype(np.float32).astype(np.float64)

    # ------------------------------------------------------------------ actions
    def decision(self, action: np.ndarray, obs: Observation) -> Decision:
        """The Decision an action vector means at this lap start (see the module docstring)."""
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(ACT_DIM), -1.0, 1.0)
        return self.decision_of(float(a[0]), float(a[1]), float(a[2]), obs)

    def decision_of(self, a0: float, a1: float, a2: float, obs: Observation) -> Decision:
        """:meth:`decision` of the action ``(a0, a1, a2)``, each already in [-1, 1]."""
        lo, hi = self.energy_bounds
        soc = obs.energy
        pit_delta = a1 * self.pit_threshold_delta
        charge_delta = a2 * self.charge_delta
        last_stint = self.finish_cap and self._last_stint(obs)
        if last_stint:  # no stop that only buys laps the car can already finish
            pit_delta = min(pit_delta, soc - obs.ref_pit_threshold - _FORCE)
        pits = soc < obs.ref_pit_threshold + pit_delta
        charge = min(max(obs.ref_charge + charge_delta, 0.0), 1.0 - soc) if pits else 0.0
        need = lo + self.reserve + _GUARD - soc  # charge the smallest lap needs
        if need > 0.0 and charge < need:  # cannot drive even the smallest lap: stop, charge
            charge = min(1.0 - soc, need + _FORCE)
            pit_delta = max(pit_delta, soc - obs.ref_pit_threshold + _FORCE)
            charge_delta = charge - obs.ref_charge
        usable = soc + charge - self.reserve - _GUARD
        if self.following(obs) and usable >= self.flat_out_energy:
            return Decision(gap_target=a0 * self.gap_change_s,
                            pit_threshold_delta=pit_delta, charge_delta=charge_delta)
        energy = lo + 0.5 * (a0 + 1.0) * (hi - lo)
        if last_stint:  # a leader spends no more than the pace that reaches the finish
            energy = min(energy, usable / max(obs.laps_remaining, 1))
        energy = max(min(energy, usable), 1e-6)
        return Decision(energy=energy, pit_threshold_delta=pit_delta, charge_delta=charge_delta)

    def decisions_of(self, actions: np.ndarray, observations: Sequence[Observation]) -> list[Decision]:
        """:meth:`decision` of each row of ``actions`` (n, 3) at its observation: the same
        decisions bit for bit, computed a column at a time (a batch of lap starts; a few rows go
        one by one, which is faster below :data:`COLUMN_ROWS`)."""
        n = len(observations)
        if n < COLUMN_ROWS:
            rows = np.asarray(actions, dtype=np.float64).reshape(n, ACT_DIM).tolist()
            # np.clip's values on floats (NaN stays NaN), as decision() clips
            return [self.decision_of(min(max(a0, -1.0), 1.0), min(max(a1, -1.0), 1.0), min(max(a2, -1.0), 1.0), o)
                    for (a0, a1, a2), o in zip(rows, observations, strict=True)]
        a = _py_min(_py_max(np.asarray(actions, dtype=np.float64).reshape(n, ACT_DIM), -1.0), 1.0)
        a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
        lo, hi = self.energy_bounds
        soc = np.array([o.energy for o in observations], dtype=np.float64)
        threshold = np.array([o.ref_pit_threshold for o in observations], dtype=np.float64)
        ref_charge = np.array([o.ref_charge for o in observations], dtype=np.float64)
        remaining = np.array([max(o.laps_remaining, 1) for o in observations], dtype=np.float64)
        following = np.array([self.following(o) for o in observations], dtype=bool)
        pit_delta = a1 * self.pit_threshold_delta
        charge_delta = a2 * self.charge_delta
        if self.finish_cap:
            last_stint = np.array([self._last_stint(o) for o in observations], dtype=bool)
            pit_delta = np.where(last_stint, _py_min(pit_delta, soc - threshold - _FORCE), pit_delta)
        else:
            last_stint = np.zeros(n, dtype=bool)
        pits = soc < threshold + pit_delta
        charge = np.where(pits, _py_min(_py_max(ref_charge + charge_delta, 0.0), 1.0 - soc), 0.0)
        need = lo + self.reserve + _GUARD - soc
        forced = (need > 0.0) & (charge < need)
        charge = np.where(forced, _py_min(1.0 - soc, need + _FORCE), charge)
        pit_delta = np.where(forced, _py_max(pit_delta, soc - threshold + _FORCE), pit_delta)
        charge_delta = np.where(forced, charge - ref_charge, charge_delta)
        usable = soc + charge - self.reserve - _GUARD
        target = following & (usable >= self.flat_out_energy)
        energy = lo + 0.5 * (a0 + 1.0) * (hi - lo)
        energy = np.where(last_stint, _py_min(energy, usable / remaining), energy)
        energy = _py_max(_py_min(energy, usable), 1e-6)
        gap_target = (a0 * self.gap_change_s).tolist()
        # positional, in the field order (energy, gap_target, pit_threshold_delta, charge_delta):
        # keywords would cost as much again as the records, a row at a time
        return [Decision(None, g, p, c) if t else Decision(e, None, p, c)
                for t, g, e, p, c in zip(target.tolist(), gap_target, energy.tolist(), pit_delta.tolist(),
                                         charge_delta.tolist(), strict=True)]

    def _last_stint(self, obs: Observation) -> bool:
        """ζ stops no more (it does not pit now, and its budget is about the pace the energy
        affords to the finish), and that pace is at least the smallest budget."""
        lo = self.energy_bounds[0]
        pace = (obs.energy - self.reserve - _GUARD) / max(obs.laps_remaining, 1)
        return obs.energy >= obs.ref_pit_threshold and pace >= lo and pace >= LAST_STINT_SHARE * obs.ref_energy


def _py_min(a: Any, b: Any) -> np.ndarray:
    """Python's ``min(a, b)`` elementwise: ``b`` where ``b < a``, else ``a`` (NaN and the sign
    of zero as the scalar path has them, which ``np.minimum`` does not promise)."""
    return np.where(b < a, b, a)


def _py_max(a: Any, b: Any) -> np.ndarray:
    """Python's ``max(a, b)`` elementwise: ``b`` where ``b > a``, else ``a``."""
    return np.where(b > a, b, a)

"""The result of one solved lap: every profile over s, and how the solver got there."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from lapmodel.errors import InputError

PROFILE_UNITS: dict[str, str] = {
    "s": "m", "v": "m/s", "y": "m", "psi": "rad", "t": "s", "energy": "fraction",
    "E_b": "fraction", "F_em": "N", "F_brake_f": "N", "F_brake_r": "N", "F_lat": "N",
    "P_motor": "W", "P_brake": "W", "P_batt": "W", "grip_front": "-", "grip_rear": "-",
    "F_drag": "N", "F_roll": "N",
}
"""Units of the profiles, as written to Parquet metadata."""


@dataclass(frozen=True)
class LapSolution:
    """A solved lap. Profiles are numpy arrays over the track grid ``s`` (n + 1 points, the
    last closes the lap), in SI units (see :data:`PROFILE_UNITS`).

    Attributes:
        s: distance along the centreline from the lap start, m.
        v, y, psi, t: speed, lateral offset (> 0 left), heading to the centreline, time.
        energy: battery energy used since the lap start, fraction of capacity.
        F_em, F_brake_f, F_brake_r, F_lat: the inputs (motor force < 0 regenerates).
        P_motor: motor power at the wheels (F_em v), W; < 0 when regenerating.
        P_brake: friction-brake power, W (>= 0).
        P_batt: battery power including powertrain and battery losses, W.
        grip_front, grip_rear: friction-circle usage per axle (1 at the limit).
        F_drag, F_roll: aerodynamic drag and rolling resistance, N.
        status: ``"solved"`` (a non-converged solve raises instead).
        ipopt_status: IPOPT's return status.
        iterations: IPOPT iterations.
        solve_time_s: wall time of the solve, s.
        lap_time_s: t(s_lap) - t(0), s.
        energy_used: energy used over the lap, fraction of capacity.
        energy_budget: the budget it was solved with, fraction of capacity.
        battery_capacity_kwh: capacity the fractions refer to.
        w, lam_w, lam_g: primal solution and multipliers (for warm starts).
    """

    s: np.ndarray
    v: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    t: np.ndarray
    energy: np.ndarray
    F_em: np.ndarray
    F_brake_f: np.ndarray
    F_brake_r: np.ndarray
    F_lat: np.ndarray
    P_motor: np.ndarray
    P_brake: np.ndarray
    P_batt: np.ndarray
    grip_front: np.ndarray
    grip_rear: np.ndarray
    F_drag: np.ndarray
    F_roll: np.ndarray
    status: str
    ipopt_status: str
    iterations: int
    solve_time_s: float
    lap_time_s: float
    energy_used: float
    energy_budget: float
    battery_capacity_kwh: float
    w: np.ndarray
    lam_w: np.ndarray | None = None
    lam_g: np.ndarray | None = None

    @property
    def E_b(self) -> np.ndarray:
        """Battery energy relative to a full battery at the lap start, fraction (1 - energy)."""
        return 1.0 - self.energy

    @property
    def energy_used_kwh(self) -> float:
        """Energy used over the lap, kWh."""
        return self.energy_used * self.battery_capacity_kwh

    @property
    def v_max_mps(self) -> float:
        """Top speed of the lap, m/s."""
        return float(np.max(self.v))

    def profile_names(self) -> list[str]:
        """Names accepted by :meth:`sample` (every profile over s)."""
        return [f.name for f in fields(self) if f.name in PROFILE_UNITS] + ["E_b"]

    def sample(self, name: str, s_grid: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Profile ``name`` at ``s_grid`` (linear interpolation; s wraps around the lap).

        Returns:
            ``(s_grid, values)`` as numpy arrays, like rockit's ``sample``.
        """
        if name not in self.profile_names():
            raise InputError(f"LapSolution.sample: unknown profile {name!r}; known: {', '.join(self.profile_names())}")
        grid = np.atleast_1d(np.asarray(s_grid, dtype=float))
        length = float(self.s[-1])
        values = getattr(self, name)
        if name == "t":  # time accumulates over laps instead of wrapping
            laps, rest = np.divmod(grid, length)
            return grid, np.interp(rest, self.s, values) + laps * self.lap_time_s
        if name == "energy":
            laps, rest = np.divmod(grid, length)
            return grid, np.interp(rest, self.s, values) + laps * self.energy_used
        return grid, np.interp(np.mod(grid, length), self.s, values)

    def time_between(self, s_from: float, s_to: float) -> float:
        """Time from ``s_from`` to ``s_to`` along the lap, wrapping through s = 0 when
        ``s_to < s_from`` (the span then covers the lap's end and start)."""
        length = float(self.s[-1])
        t_from = float(np.interp(s_from % length, self.s, self.t))
        t_to = float(np.interp(s_to % length, self.s, self.t))
        dt = t_to - t_from
        return dt if s_to % length >= s_from % length else dt + self.lap_time_s

    def energy_breakdown_kwh(self) -> dict[str, float]:
        """Where the lap's energy goes, kWh (trapezoidal integrals over the lap).

        Over a periodic lap the motor's net work at the wheels equals drag + rolling
        resistance + friction braking (kinetic and potential energy return to their start
        values); the battery supplies that plus the powertrain and battery losses.
        """
        dt = np.diff(self.t)

        def over_time(p: np.ndarray) -> float:
            return float(np.sum(0.5 * (p[1:] + p[:-1]) * dt)) / 3.6e6

        def over_path(f: np.ndarray) -> float:  # drag and rolling act along the car's path
            path = (self.v[1:] + self.v[:-1]) * 0.5 * dt
            return float(np.sum(0.5 * (f[1:] + f[:-1]) * path)) / 3.6e6

        return {
            "battery": self.energy_used_kwh,
            "motor_drive": over_time(np.maximum(self.P_motor, 0.0)),
            "regenerated": -over_time(np.minimum(self.P_motor, 0.0)),
            "drag": over_path(self.F_drag),
            "rolling": over_path(self.F_roll),
            "friction_brakes": over_time(self.P_brake),
            "losses": over_time(self.P_batt - self.P_motor),
        }

    def profiles(self) -> dict[str, np.ndarray]:
        """Every profile by name (for tables and plots)."""
        out = {name: np.asarray(getattr(self, name)) for name in PROFILE_UNITS if name != "E_b"}
        out["E_b"] = self.E_b
        return out

"""Lap plans of the two-car game and the evaluation of a pairing of plans, with no re-solve.

A :class:`Plan` is what a car commits to in the open-loop lap game: its whole flying lap as
a state trajectory over s (speed ``v``, lateral offset ``y``, heading ``psi`` and time ``t``
at the nodes of the lap OCP) and the rates between the nodes (the lateral force ``F_lat``,
which fixes the path curvature, and ``dv/ds``). What a plan's lap time and line are does not
depend on the rival; what does (:meth:`PairingModel.evaluate`):

* who is ahead at the line and at the measurement points (Delta p, eq. 5 of de Vries et al.);
* eq. 3 for each car with its own Delta p_i (as :mod:`lapmodel.lap_game` writes it, bounded
  as ``m / sqrt(1 + m^2)``);
* the energy the car needs to drive its plan in the rival's wake, by inverse dynamics: the
  node's ``dv/ds`` gives ``a_x``; the longitudinal tyre force ``f_x = m a_x + drag + rolling
  + m g sin(slope)`` follows with the pairing's drag and downforce factors (from the actual
  gaps); its split into motor, regeneration and friction brakes is the convex problem "least
  battery power subject to the motor's force, power and regeneration limits and both
  friction circles" (the circles move with the downforce), solved per node in closed form
  (:func:`split_forces`).

Violations are priced as elastic slacks by ONE formula (:func:`arrival_delay`,
:func:`priced_objective`), which the best-response NLP (:mod:`lapmodel.nash.mixture`) uses
symbolically and this module numerically, so payoffs stay continuous:

* an energy overrun delays the car's arrival by ``2 |dT/dE| overrun`` (dT/dE: the slope of
  its free-air frontier at its budget);
* a force above a limit (either friction circle, the motor's force or power) delays it by
  ``2 sum_k tau_k (F/F_max - 1)^+``, ``tau_k`` the time the car spends at node k;
* Delta p at the line and the lap time are taken after the delay;
* an eq. 3 intrusion costs ``4`` objective units per unit of the deepest bounded-margin
  intrusion over the lap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from lapmodel.aero import downforce_factor, drag_factor, interaction_params
from lapmodel.errors import InputError
from lapmodel.lapsolution import LapSolution
from lapmodel.nash.lap_game import GameParams, measurement_nodes
from lapmodel.track.circuit import Track
from lapmodel.vehicle import G, VehicleParams, build_node_model

ENERGY_PRICE = 2.0
"""Arrival delay per unit of energy overrun, in units of the frontier's |dT/dE|."""
FORCE_PRICE = 10.0
"""Arrival delay per unit of relative force excess, in units of the time at the node."""
INTRUSION_PRICE = 4.0
"""Objective units (Delta p units) per unit of the deepest bounded eq. 3 intrusion."""
VIOLATION_TOL = 1e-4
"""An outcome whose overrun, force excess or intrusion exceeds this is a violation."""
ENERGY_SLACK = 1e-6
FORCE_SLACK = 1e-6
MARGIN_SLACK = 1e-7
"""What is priced is the violation beyond these (energy as a fraction of capacity, force
excess relative, bounded margin): an IPOPT solution meets its constraints only to about
1e-8 in scaled units, and that is not a violation of the plan."""


@dataclass(frozen=True, eq=False)
class Plan:
    """One car's committed lap (module docstring); arrays over the nodes 0..N-1.

    Attributes:
        car: 0 for A, 1 for B.
        label: where it came from (e.g. "single-car", "response", "round 3 cold").
        v, y, psi: speed (m/s), lateral offset (m), heading to the centreline (rad).
        t: time at nodes 0..N (N + 1 entries; absolute: A starts at 0, B at the gap).
        f_lat: lateral tyre force (N), the rate of the heading.
        dvds: dv/ds (1/s), the rate of the speed.
    """

    car: int
    label: str
    v: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    t: np.ndarray
    f_lat: np.ndarray
    dvds: np.ndarray

    @property
    def lap_time_s(self) -> float:
        """t(s_lap) - t(0) of the plan itself (no violation delay)."""
        return float(self.t[-1] - self.t[0])

    def distance(self, other: Plan) -> float:
        """Largest node difference in units of the ibr tolerances (< 1: the same lap)."""
        return float(max(np.max(np.abs(self.v - other.v)) / 0.05, np.max(np.abs(self.y - other.y)) / 0.02,
                         np.max(np.abs(self.psi - other.psi)) / 0.005, np.max(np.abs(self.t - other.t)) / 0.002))


@dataclass(frozen=True, eq=False)
class CarOutcome:
    """One car's side of a pairing (energies are fractions of capacity, times in s)."""

    cost_s: float
    """w_pos times Problem 1's priced objective (s of lap-time equivalent)."""
    delta_p_line: float
    lap_time_s: float
    """Plan's lap time plus its violation delay."""
    delay_s: float
    """The priced delay: ENERGY_PRICE |dT/dE| (overrun - slack) + FORCE_PRICE excess_time_s."""
    excess_time_s: float
    """Time at the nodes times their relative force excess over the slack, summed (s)."""
    energy_used: float
    overrun: float
    force_excess: float
    """Largest relative excess over a force limit at any node."""
    intrusion: float
    """Deepest bounded eq. 3 intrusion (0 when eq. 3 holds)."""
    excess: np.ndarray
    """Relative force excess per node, rows front circle, rear circle, motor."""
    f_em: np.ndarray
    f_brake_f: np.ndarray
    f_brake_r: np.ndarray
    p_batt: np.ndarray
    drag: np.ndarray
    downforce: np.ndarray

    @property
    def violation(self) -> float:
        """The largest of overrun, force excess and intrusion."""
        return max(self.overrun, self.force_excess, self.intrusion)


@dataclass(frozen=True, eq=False)
class Pairing:
    """Plans a (car A) and b (car B) driven together."""

    cars: tuple[CarOutcome, CarOutcome]
    gap_end_s: float
    """t_B - t_A at the next line, both cars' delays included."""


def arrival_delay(overrun: Any, excess_time: Any, dtde: Any) -> Any:
    """Delay of a car's arrival for its violations (s); numbers or CasADi symbols.

    Args:
        overrun: energy used beyond the budget (fraction of capacity, >= 0).
        excess_time: sum over nodes of the time there times the relative force excess (s).
        dtde: |dT/dE| of the car's free-air frontier at its budget (s per unit fraction).
    """
    return ENERGY_PRICE * dtde * overrun + FORCE_PRICE * excess_time


def physical_delay(overrun: float, excess_time: float, dtde: float) -> float:
    """A first-order estimate of what the violations of :func:`arrival_delay` cost a car that
    keeps its line (s): the race's lap time of a committed plan, where the prices are the game's.

    An energy overrun is met by saving it, at the frontier's |dT/dE|. A relative force excess e
    at a node is met by driving there 1/sqrt(1+e) as fast, about e/2 more of its time: cornering,
    drag, and the braking and driving forces of the same speed profile all go with v^2 along a
    given line (the downforce that sets the grip goes with v^2 too, so this is the least it costs).
    """
    return dtde * overrun + 0.5 * excess_time


def priced_objective(t_end: Any, t0: Any, t_rival_end: Any, delay: Any, intrusion: Any,
                     params: GameParams, tanh: Any = np.tanh) -> Any:
    """Problem 1's objective ``Delta p(s_lap) + T / w_pos`` after the delay, plus the eq. 3
    price (objective units; numbers or CasADi symbols with ``tanh=ca.tanh``)."""
    arrive = t_end + delay
    return (tanh(params.k_pos * (arrive - t_rival_end)) + (arrive - t0) / params.w_pos
            + INTRUSION_PRICE * intrusion)


def plan_from_solution(sol: LapSolution, car: int, track: Track, vehicle: VehicleParams,
                       label: str, t0: float | None = None) -> Plan:
    """The plan of a solved lap: its states, F_lat and dv/ds from the solve's own forces.

    ``t0`` moves its clock to start there (a single-car lap is solved from t = 0, and car B
    starts at the gap); by default the solve's own clock is kept.
    """
    n = len(track.s) - 1
    v, y, psi = (np.asarray(a, float)[:n] for a in (sol.v, sol.y, sol.psi))
    dtds = (1.0 - track.curvature[:n] * y) / (v * np.cos(psi))
    f_x = sol.F_em[:n] - sol.F_brake_f[:n] - sol.F_brake_r[:n]
    a_x = (f_x - sol.F_drag[:n] - sol.F_roll[:n] - vehicle.mass * G * np.sin(track.slope[:n])) / vehicle.mass
    t = np.asarray(sol.t, float).copy()
    if t0 is not None:
        t += t0 - t[0]
    return Plan(car, label, v, y, psi, t, np.asarray(sol.F_lat, float)[:n].copy(), a_x * dtds)


def node_weights(track: Track) -> np.ndarray:
    """Trapezoidal weights of a periodic rate: sum_k w_k r_k is the integral over the lap."""
    ds = np.diff(track.s)
    return 0.5 * (ds + np.roll(ds, 1))


class PairingModel:
    """The pairing quantities of one game (track, car, constants), built once.

    ``interaction`` is the CasADi function of both cars' lines that the best-response NLP
    uses symbolically: (own v, y, t; rival y, t) -> drag and downforce factors per node, the
    bounded eq. 3 margin per node (own Delta p, held) and the rival's time at the line.
    """

    def __init__(self, track: Track, vehicle: VehicleParams, params: GameParams, slipstream: bool,
                 gap: float, budgets: tuple[float, float], dtde: tuple[float, float]) -> None:
        self.track, self.vehicle, self.params, self.slipstream = track, vehicle, params, slipstream
        self.gap, self.budgets, self.dtde = gap, budgets, dtde
        self.t0 = (0.0, gap)  # A starts at t = 0, B at t = gap (DESIGN.md)
        self.n = n = len(track.s) - 1
        self.model = build_node_model(vehicle)
        self.weights = node_weights(track)
        self.trk = np.vstack([track.curvature[:n], track.banking[:n], track.slope[:n]])
        self.inter = interaction_params({"aero_interaction": vehicle.aero_interaction})
        self.nodes = measurement_nodes(track)
        v, y, t = ca.SX.sym("v", n), ca.SX.sym("y", n), ca.SX.sym("t", n + 1)
        yr, tr = ca.SX.sym("yr", n), ca.SX.sym("tr", n + 1)
        self.interaction = ca.Function("interaction", [v, y, t, yr, tr], list(self.interaction_exprs(v, y, t, yr, tr)))
        self._signals = self.model.signals.map(n)
        self._limits = self.model.limits.map(n)
        self._rates = self.model.rates.map(n)
        self._check_monotone_power()

    def interaction_exprs(self, v: Any, y: Any, t: Any, yr: Any, tr: Any) -> tuple[Any, Any, Any]:
        """Drag factor, downforce factor and bounded eq. 3 margin per node (CasADi)."""
        n, p = self.n, self.params
        t_gap, y_gap = t[:n] - tr[:n], y - yr
        if self.slipstream:
            drag = drag_factor(t_gap, y_gap, v, self.inter)
            down = downforce_factor(t_gap, y_gap, v, self.inter)
        else:
            drag, down = ca.DM.ones(n), ca.DM.ones(n)
        sampled = [ca.tanh(p.k_pos * (t[int(j)] - tr[int(j)])) for j in self.nodes]
        owner = np.searchsorted(self.nodes, np.arange(n), side="right") - 1
        dp = ca.vertcat(*[sampled[int(o)] for o in owner])
        now = ca.tanh(p.k_pos * t_gap)
        if p.ellipse_order == "instant":
            dp = now
        elif p.ellipse_order == "max":
            dp = 0.5 * (dp + now + ca.sqrt((dp - now) ** 2 + 1e-4))
        margin = (t_gap / p.t_min_s) ** 2 + (y_gap / p.y_min_m) ** 2 - 1.0 - p.theta * (dp - 1.0)
        return drag, down, margin / ca.sqrt(1.0 + margin**2)

    def _check_monotone_power(self) -> None:
        # The closed-form split takes the least motor force that the grip allows; that is the
        # least battery power only while P_batt rises with F_em over the motor's whole range.
        vp = self.vehicle
        for v in (self.params_v_min(), 100.0):
            f = -vp.regen_force_max
            slope = v + 2 * vp.loss_alpha * f - vp.loss_beta * v
            if slope <= 0:
                raise InputError(f"vehicle {vp.name}: battery power falls with regenerative force at "
                                 f"{v:g} m/s (loss model); the inverse-dynamics split assumes it rises")

    @staticmethod
    def params_v_min() -> float:
        """Lowest speed the lap OCP allows (m/s)."""
        from lapmodel.ocp_config import OCPConfig

        return OCPConfig().v_min

    def evaluate(self, a: Plan, b: Plan) -> Pairing:
        """Both cars' outcomes when A drives ``a`` and B drives ``b`` (no re-solve)."""
        out = (self.car_outcome(a, b), self.car_outcome(b, a))
        gap_end = (b.t[-1] + out[1].delay_s) - (a.t[-1] + out[0].delay_s)
        return Pairing(out, float(gap_end))

    def car_outcome(self, own: Plan, rival: Plan) -> CarOutcome:
        """``own``'s outcome against ``rival`` (the rival's plan is taken as it is)."""
        i, n, vp = own.car, self.n, self.vehicle
        drag, down, bounded = (np.asarray(e).ravel() for e in
                               self.interaction(own.v, own.y, own.t, rival.y, rival.t))
        x = np.vstack([own.v, own.y, own.psi, np.zeros(n), np.zeros(n)])
        fac = np.vstack([drag, down])
        lat_only = np.vstack([np.zeros((3, n)), own.f_lat])
        sig = _rows(self._signals(x, lat_only, self.trk, fac))
        dtds = _rows(self._rates(x, lat_only, self.trk, fac))[3]
        f_x = vp.mass * own.dvds / dtds + sig[5] + sig[6] + vp.mass * G * np.sin(self.trk[2])
        sig_fx = _rows(self._signals(x, np.vstack([f_x, np.zeros((2, n)), own.f_lat]), self.trk, fac))
        f_em, f_bf, f_br = split_forces(f_x, own.f_lat, own.v, sig_fx[3], sig_fx[4], vp)
        u = np.vstack([f_em, f_bf, f_br, own.f_lat])
        grip_f, grip_r, power = _rows(self._limits(x, u, self.trk, fac))
        excess = force_excess(grip_f, grip_r, power, f_em, vp)
        p_batt = _rows(self._signals(x, u, self.trk, fac))[2]
        energy = float(np.sum(self.weights * p_batt * dtds)) / vp.battery_capacity_j
        overrun = max(0.0, energy - self.budgets[i])
        intrusion = max(0.0, -float(np.min(bounded)))
        tau = self.weights * dtds
        priced = np.maximum(excess - FORCE_SLACK, 0.0)
        excess_time = float(np.sum(tau * priced.sum(axis=0)))
        delay = float(arrival_delay(max(0.0, overrun - ENERGY_SLACK), excess_time, self.dtde[i]))
        cost = priced_objective(own.t[-1], own.t[0], rival.t[-1], delay, max(0.0, intrusion - MARGIN_SLACK),
                                self.params)
        return CarOutcome(float(cost) * self.params.w_pos, float(np.tanh(self.params.k_pos * (own.t[-1] + delay - rival.t[-1]))),
                          own.lap_time_s + delay, delay, excess_time, energy, overrun, float(np.max(excess)), intrusion,
                          excess, f_em, f_bf, f_br, p_batt, drag, down)


def _rows(out: Any) -> np.ndarray:
    """A mapped CasADi function's output(s) as a 2-D array, one row per output row."""
    if isinstance(out, list | tuple):
        return np.vstack([np.asarray(o).ravel() for o in out])
    return np.asarray(out)


def force_excess(grip_f: np.ndarray, grip_r: np.ndarray, power: np.ndarray, f_em: np.ndarray,
                 vp: VehicleParams) -> np.ndarray:
    """Relative excess over each force limit per node, rows (front circle, rear circle, motor).

    The grip ratios are squared force ratios (friction-circle usage); the motor's is the larger
    of force over its torque limit and power over its limit.
    """
    motor = np.maximum(f_em / vp.drive_force_max, power)
    return np.maximum(0.0, np.vstack([np.sqrt(np.maximum(grip_f, 0.0)), np.sqrt(np.maximum(grip_r, 0.0)), motor]) - 1.0)


def _peak(fz: np.ndarray, vp: VehicleParams) -> np.ndarray:
    # mu(Fz) Fz per axle of two wheels: the friction circle of lapmodel.vehicle.build_node_model
    fz_wheel = fz / 2.0
    mu = vp.mu0 * (1.0 - vp.load_sensitivity * (fz_wheel - vp.nominal_wheel_load) / vp.nominal_wheel_load)
    return np.maximum(mu * fz, 1.0)


def split_forces(f_x: np.ndarray, f_lat: np.ndarray, v: np.ndarray, fz_f: np.ndarray, fz_r: np.ndarray,
                 vp: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Motor, front-brake and rear-brake force per node that give the tyre force ``f_x``.

    Battery power rises with the motor force over its range (checked when the model is
    built), so the least power is the least motor force the limits allow:

    * driving (``f_x >= 0``): the motor gives it all, no brakes;
    * braking within grip: the rear axle takes as much as its circle allows
      (``X_r = max(f_x, -R_r)``, ``R_r`` the longitudinal room left by the lateral force),
      the motor regenerates as much of that as its limits allow and the brakes do the rest;
    * beyond grip: the split of ``f_x`` between the axles that minimises the summed relative
      excess over both circles (a convex 1-D problem, solved by golden section), then the
      same regeneration rule.

    The axle loads depend on ``f_x`` only (load transfer), so ``fz_f, fz_r`` are given.
    """
    lat_f = f_lat * vp.front_weight_fraction           # F_lat l_r / L
    lat_r = f_lat * (1.0 - vp.front_weight_fraction)   # F_lat l_f / L
    # the circles are as large as the best-response NLP's: a cornering axle has only a few
    # newtons of longitudinal room left, and FORCE_SLACK is part of it there
    pk_f, pk_r = (1.0 + FORCE_SLACK) * _peak(fz_f, vp), (1.0 + FORCE_SLACK) * _peak(fz_r, vp)
    room_f2, room_r2 = pk_f**2 - lat_f**2, pk_r**2 - lat_r**2
    room_f, room_r = np.sqrt(np.maximum(room_f2, 0.0)), np.sqrt(np.maximum(room_r2, 0.0))
    braking = f_x < 0.0
    within = (room_f2 >= 0) & (room_r2 >= 0) & (f_x >= -(room_f + room_r))
    x_r = np.where(braking, np.maximum(f_x, -room_r), f_x)
    hard = braking & ~within
    if np.any(hard):
        fx, lf, lr, pf, pr = f_x[hard], lat_f[hard], lat_r[hard], pk_f[hard], pk_r[hard]

        def total(x_f: np.ndarray) -> np.ndarray:  # a tiny tie-break keeps the rear (regen) side
            return (np.maximum(np.hypot(x_f, lf) / pf - 1.0, 0.0) + np.maximum(np.hypot(fx - x_f, lr) / pr - 1.0, 0.0)
                    + 1e-9 * np.abs(x_f) / pf)

        lo, hi = fx.copy(), np.zeros_like(fx)
        ratio = 0.5 * (np.sqrt(5.0) - 1.0)
        for _ in range(80):
            m1, m2 = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
            left = total(m1) <= total(m2)
            hi = np.where(left, m2, hi)
            lo = np.where(left, lo, m1)
        x_r[hard] = fx - 0.5 * (lo + hi)
    lowest = np.maximum(-vp.regen_force_max, -vp.regen_power_max / v)
    f_em = np.where(braking, np.maximum(lowest, x_r), f_x)
    f_br = np.where(braking, f_em - x_r, 0.0)
    f_bf = np.where(braking, x_r - f_x, 0.0)
    return f_em, np.maximum(f_bf, 0.0), np.maximum(f_br, 0.0)

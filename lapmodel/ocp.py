"""The single-car minimum-lap-time problem (Problem 1 of the paper, one car in free air).

A flying lap: speed, lateral offset and heading are periodic (the lap ends in the state it
started in), ``t(0) = t0`` (0 unless the game sets it), and the battery energy used over the
lap is at most ``budget`` (fraction of capacity): ``E_b(0) - E_b(s_lap) <= budget * E_cap``.
Minimise ``t(s_lap) - t0``, which is what Problem 1's objective ``Δp(s_lap) + t(s_lap)/w_pos``
reduces to with no other car (Δp constant), subject to the car's dynamics
(:mod:`lapmodel.vehicle`), the track edges minus half the car's width, grip per axle and the
motor's force and power limits.

The problem is declared in one fixed order, like rockit: states and controls, dynamics,
constraints, objective, and the discretisation from :class:`OCPConfig`. The dynamics are
discretised with the trapezoidal rule on the track's grid (implicit, A-stable, second
order); all decision variables are scaled to O(1), and grip and power limits are written as
ratios to their maxima. The NLP is a single CasADi SX ``nlpsol`` (IPOPT with MUMPS), built
once per (track, vehicle, ds) and re-solved with new parameters and a warm start.

Transcription of one car for the two-car game (:func:`build_car_nlp` -> :class:`CarNLP`):

* ``w`` stacks, for node ``k = 0..N-1``, the scaled ``v_k, y_k, psi_k, t_{k+1}, e_{k+1},
  F_em,k, F_bf,k, F_br,k, F_lat,k``; periodic quantities at node N are node 0's, and
  ``t_0 = t0``, ``e_0 = 0`` are not variables. ``lbw, ubw, w0`` are numeric.
* ``g`` (bounds ``lbg, ubg``) holds the trapezoidal defects, the grip and power ratios and
  the energy constraint ``e_N - budget <= 0``.
* ``p`` stacks the parameters ``[budget, t0, drag_factor (N), down_factor (N)]``; the game
  substitutes ``drag_factor`` and ``down_factor`` (``ca.substitute``) with expressions of
  both cars' variables, and sets ``t0`` of the car that starts behind to the gap.
* ``t, y, v, psi, e`` are the unscaled per-node expressions (N + 1 entries, node N closes
  the lap), ``lap_time = t_N - t0`` and ``objective`` the scaled lap time.
* :func:`solution_from_vector` turns a solution vector (and multipliers) into a LapSolution.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from lapmodel.errors import InputError, SolveError
from lapmodel.interrupts import raise_if_interrupted
from lapmodel.lapsolution import LapSolution
from lapmodel.ocp_config import OCPConfig
from lapmodel.track.circuit import Track
from lapmodel.vehicle import G, VehicleParams, build_node_model

# Scales of the decision variables: unscaled = scale * w (t is measured from t0).
_SCALES = np.array([50.0, 5.0, 0.2, 100.0, 0.1, 1e4, 1e4, 1e4, 2e4])
_NX, _NU = 5, 4


@dataclass(frozen=True)
class CarNLP:
    """One car's transcription, for :class:`LapOCP` and the two-car game (module docstring)."""

    w: ca.SX
    lbw: np.ndarray
    ubw: np.ndarray
    w0: np.ndarray
    g: ca.SX
    lbg: np.ndarray
    ubg: np.ndarray
    p: ca.SX
    budget: ca.SX
    t0: ca.SX
    drag_factor: ca.SX
    down_factor: ca.SX
    t: ca.SX
    y: ca.SX
    v: ca.SX
    psi: ca.SX
    e: ca.SX
    lap_time: ca.SX
    objective: ca.SX
    n: int
    track: Track
    vehicle: VehicleParams
    config: OCPConfig
    signals: ca.Function = field(repr=False)
    """Maps ``(w, p)`` to the (N + 1)-node profiles for :class:`LapSolution`."""

    def p_value(self, budget: float, t0: float = 0.0, drag: float | np.ndarray = 1.0,
                down: float | np.ndarray = 1.0) -> np.ndarray:
        """Numeric parameter vector: budget, t0, and drag/downforce factors (scalar or per node)."""
        return np.concatenate([[budget, t0], np.broadcast_to(drag, (self.n,)), np.broadcast_to(down, (self.n,))])


def build_car_nlp(track: Track, vehicle: VehicleParams, config: OCPConfig = OCPConfig(),  # noqa: B008 (frozen)
                  prefix: str = "") -> CarNLP:
    """Transcribe one car's lap on ``track`` (trapezoidal, scaled); see the module docstring.

    Args:
        track: the closed track grid (n + 1 points, the last equals the first).
        vehicle: the car.
        config: bounds and solver settings.
        prefix: prefix of the symbol names (the game builds two cars).
    """
    n = len(track.s) - 1
    if n < 10:
        raise InputError(f"track {track.name}: grid of {n} intervals is too coarse for a lap")
    model = build_node_model(vehicle)
    ds = np.diff(track.s)

    # States and controls (scaled), one column per node.
    W = ca.SX.sym(f"{prefix}w", _NX + _NU, n)
    budget = ca.SX.sym(f"{prefix}budget")
    t0 = ca.SX.sym(f"{prefix}t0")
    drag_factor = ca.SX.sym(f"{prefix}drag_factor", n)
    down_factor = ca.SX.sym(f"{prefix}down_factor", n)
    sc = ca.DM(_SCALES)
    Z = ca.diag(sc) @ W  # unscaled
    vyp = Z[0:3, :]
    t_next, e_next = Z[3, :], Z[4, :]
    U = Z[5:9, :]
    t_nodes = ca.horzcat(ca.DM.zeros(1, 1), t_next)  # relative to t0, nodes 0..N
    e_nodes = ca.horzcat(ca.DM.zeros(1, 1), e_next)

    # Dynamics: x_{k+1} - x_k = ds/2 (f_k + f_{k+1}), periodic in v, y, psi and the controls.
    trk = ca.DM(np.vstack([track.curvature[:n], track.banking[:n], track.slope[:n]]))
    fac = ca.horzcat(drag_factor, down_factor).T
    X = ca.vertcat(vyp, t_nodes[:, :n], e_nodes[:, :n])
    F = model.rates.map(n)(X, U, trk, fac)
    F_next = ca.horzcat(F[:, 1:], F[:, 0])
    half_ds = ca.DM(0.5 * ds).T
    d_vyp = ca.horzcat(vyp[:, 1:], vyp[:, 0]) - vyp - (F[0:3, :] + F_next[0:3, :]) * ca.repmat(half_ds, 3, 1)
    d_te = ca.vertcat(t_nodes[:, 1:] - t_nodes[:, :n], e_nodes[:, 1:] - e_nodes[:, :n]) \
        - (F[3:5, :] + F_next[3:5, :]) * ca.repmat(half_ds, 2, 1)
    defects = ca.vertcat(d_vyp, d_te) / ca.repmat(sc[0:5], 1, n)

    # Constraints: grip per axle and motor power as ratios to their maxima; the energy budget.
    grip_f, grip_r, power = model.limits.map(n)(X, U, trk, fac)
    regen_ratio = vehicle.regen_power_max / vehicle.motor_power_max
    g = ca.vertcat(ca.vec(defects), grip_f.T, grip_r.T, power.T, (e_nodes[0, n] - budget) / 0.1)
    lbg = np.concatenate([np.zeros(_NX * n), np.full(2 * n, -np.inf), np.full(n, -regen_ratio), [-np.inf]])
    ubg = np.concatenate([np.zeros(_NX * n), np.ones(3 * n), [0.0]])

    # Objective: the lap time, scaled, plus a small penalty on control changes: the
    # trapezoidal rule leaves odd-even control oscillations unpenalised (they cost no time).
    lap_time = t_nodes[0, n]
    dU = ca.horzcat(W[5:9, 1:], W[5:9, 0]) - W[5:9, :]
    objective = (lap_time / _SCALES[3] + config.control_smoothing * ca.sumsqr(dU) * (10.0 / np.median(ds))
                 + config.energy_weight * e_nodes[0, n])

    lbw, ubw = _bounds(track, vehicle, config, n)
    p = ca.vertcat(budget, t0, drag_factor, down_factor)
    w = ca.vec(W)
    p_motor, p_brake, p_batt, _, _, f_drag, f_roll = model.signals.map(n)(X, U, trk, fac)
    aux = ca.vertcat(p_motor, p_brake, p_batt, grip_f, grip_r, f_drag, f_roll)
    profiles = ca.vertcat(ca.horzcat(vyp, vyp[:, 0]), t0 + t_nodes, e_nodes, ca.horzcat(U, U[:, 0]),
                          ca.horzcat(aux, aux[:, 0]))
    signals = ca.Function("profiles", [w, p], [profiles])
    return CarNLP(
        w=w, lbw=lbw, ubw=ubw, w0=initial_guess(track, vehicle, config), g=g, lbg=lbg, ubg=ubg,
        p=p, budget=budget, t0=t0, drag_factor=drag_factor, down_factor=down_factor,
        t=(t0 + t_nodes).T, y=ca.horzcat(vyp[1, :], vyp[1, 0]).T, v=ca.horzcat(vyp[0, :], vyp[0, 0]).T,
        psi=ca.horzcat(vyp[2, :], vyp[2, 0]).T, e=e_nodes.T, lap_time=lap_time, objective=objective,
        n=n, track=track, vehicle=vehicle, config=config, signals=signals,
    )


def _bounds(track: Track, vp: VehicleParams, cfg: OCPConfig, n: int) -> tuple[np.ndarray, np.ndarray]:
    half = 0.5 * vp.width + cfg.edge_margin
    y_hi = track.width_left[:n] - half
    y_lo = -(track.width_right[:n] - half)
    if np.any(y_hi <= y_lo):
        k = int(np.argmax(y_hi <= y_lo))
        raise InputError(f"track {track.name}: at s = {track.s[k]:.0f} m the track is narrower than the car "
                         f"({track.width_left[k] + track.width_right[k]:.2f} m < {2 * half:.2f} m)")
    lo = np.empty((_NX + _NU, n))
    hi = np.empty((_NX + _NU, n))
    lo[0], hi[0] = cfg.v_min, cfg.v_max
    lo[1], hi[1] = y_lo, y_hi
    lo[2], hi[2] = -cfg.psi_max, cfg.psi_max
    lo[3], hi[3] = 0.0, np.inf
    lo[4], hi[4] = -1.0, 1.0
    lo[5], hi[5] = -vp.regen_force_max, vp.drive_force_max
    lo[6], hi[6] = 0.0, cfg.brake_force_max
    lo[7], hi[7] = 0.0, cfg.brake_force_max
    lo[8], hi[8] = -4.0 * vp.mass * G, 4.0 * vp.mass * G
    s = _SCALES[:, None]
    return (lo / s).ravel(order="F"), (hi / s).ravel(order="F")


def initial_guess(track: Track, vp: VehicleParams, cfg: OCPConfig) -> np.ndarray:
    """A quasi-steady point-mass lap on the centreline: cornering-limited speed, then
    forward (power) and backward (braking) passes over two laps so it is periodic."""
    n = len(track.s) - 1
    k = np.abs(track.curvature[:n])
    ds = np.diff(track.s)
    aero = 0.5 * vp.air_density * vp.cla * vp.mu0 / vp.mass
    with np.errstate(divide="ignore"):
        v_lim = np.sqrt(vp.mu0 * G / np.maximum(k - aero, 1e-9))
    v = np.minimum(v_lim, cfg.v_max * 0.9)
    for _ in range(2):
        for i in range(2 * n):  # forward: accelerate with the power and force limits
            a, b = i % n, (i + 1) % n
            f = min(vp.drive_force_max, vp.motor_power_max / v[a]) - 0.5 * vp.air_density * vp.cda * v[a] ** 2
            v[b] = min(v[b], np.sqrt(v[a] ** 2 + 2 * ds[a] * max(f, 0.0) / vp.mass))
        for i in range(2 * n, 0, -1):  # backward: brake at about mu g
            a, b = i % n, (i - 1) % n
            v[b] = min(v[b], np.sqrt(v[a] ** 2 + 2 * ds[b] * vp.mu0 * G))
    v = np.maximum(v, cfg.v_min)
    v_next = np.roll(v, -1)
    a_x = (v_next**2 - v**2) / (2 * ds)
    f_need = vp.mass * a_x + 0.5 * vp.air_density * vp.cda * v**2
    f_em = np.clip(f_need, -vp.regen_force_max, np.minimum(vp.drive_force_max, vp.motor_power_max / v))
    brake = np.maximum(0.0, f_em - f_need)
    t_next = np.cumsum(ds * 0.5 * (1 / v + 1 / v_next))
    p_est = np.maximum(f_em * v, 0.0) + np.minimum(f_em * v, 0.0) * 0.8
    e_next = np.cumsum(p_est * ds / v) / vp.battery_capacity_j
    z = np.vstack([v, np.zeros(n), np.zeros(n), t_next, e_next, f_em, 0.6 * brake, 0.4 * brake,
                   vp.mass * v**2 * track.curvature[:n]])
    return (z / _SCALES[:, None]).ravel(order="F")


def solution_from_vector(nlp: CarNLP, w: np.ndarray, p: np.ndarray, *, status: str = "solved",
                         ipopt_status: str = "", iterations: int = 0, solve_time_s: float = 0.0,
                         lam_w: np.ndarray | None = None, lam_g: np.ndarray | None = None) -> LapSolution:
    """Turn a solution vector of ``nlp`` (and the parameters it was solved with) into a LapSolution."""
    prof = np.asarray(nlp.signals(w, p))
    t = prof[3]
    return LapSolution(
        s=np.asarray(nlp.track.s, dtype=float).copy(), v=prof[0], y=prof[1], psi=prof[2], t=t,
        energy=prof[4], F_em=prof[5], F_brake_f=prof[6], F_brake_r=prof[7], F_lat=prof[8],
        P_motor=prof[9], P_brake=prof[10], P_batt=prof[11], grip_front=np.sqrt(np.maximum(prof[12], 0)),
        grip_rear=np.sqrt(np.maximum(prof[13], 0)), F_drag=prof[14], F_roll=prof[15], status=status, ipopt_status=ipopt_status,
        iterations=int(iterations), solve_time_s=float(solve_time_s), lap_time_s=float(t[-1] - t[0]),
        energy_used=float(prof[4][-1]), energy_budget=float(p[0]),
        battery_capacity_kwh=nlp.vehicle.battery_capacity_kwh, w=np.asarray(w, dtype=float).ravel().copy(),
        lam_w=None if lam_w is None else np.asarray(lam_w).ravel().copy(),
        lam_g=None if lam_g is None else np.asarray(lam_g).ravel().copy(),
    )


class LapOCP:
    """Problem 1 for one car in free air, built once and re-solved at new budgets.

    >>> ocp = LapOCP(track, vehicle)            # doctest: +SKIP
    >>> sol = ocp.solve(0.06)                   # doctest: +SKIP
    >>> faster = ocp.solve(0.07, warm=sol)      # doctest: +SKIP
    """

    def __init__(self, track: Track, vehicle: VehicleParams, config: OCPConfig = OCPConfig()) -> None:  # noqa: B008 (frozen)
        t_start = time.perf_counter()
        self.nlp = build_car_nlp(track, vehicle, config)
        problem = {"x": self.nlp.w, "p": self.nlp.p, "f": self.nlp.objective, "g": self.nlp.g}
        self._problem = problem
        self._solver = ca.nlpsol("lap", "ipopt", problem, _ipopt_options(config, adaptive=True))
        self._fallback: ca.Function | None = None
        self.build_time_s = time.perf_counter() - t_start

    def solve(self, budget: float, warm: LapSolution | None = None, *, t0: float = 0.0,
              drag: float | np.ndarray = 1.0, down: float | np.ndarray = 1.0) -> LapSolution:
        """Minimum-time lap with at most ``budget`` (fraction of capacity) of battery energy.

        Args:
            budget: energy budget, fraction of battery capacity, in (0, 1].
            warm: a solution of this problem to start from (its primal solution).
            t0: clock at the lap start, s.
            drag, down: drag and downforce factors, scalar or one per node (1: free air);
                e.g. a best response to another car's fixed slipstream.

        Raises:
            InputError: the budget is outside (0, 1].
            SolveError: IPOPT did not converge (its status and iterations are in the error).
        """
        if not (isinstance(budget, int | float) and 0.0 < budget <= 1.0):
            raise InputError(f"energy budget: must be in (0, 1] (fraction of battery capacity), got {budget!r}")
        nlp = self.nlp
        p = nlp.p_value(float(budget), t0, drag, down)
        # A warm start is the previous primal solution: with IPOPT's adaptive barrier it
        # takes about half the iterations of a cold start (measured: 21 vs 40 at ds = 5 m),
        # and it needs no second solver (warm_start_init_point would: 2.5 s to create).
        x0 = nlp.w0 if warm is None else warm.w
        t_start = time.perf_counter()
        res, ipopt_status, iterations = self._run(self._solver, x0, p)
        if ipopt_status != "Solve_Succeeded":
            # The adaptive barrier occasionally stalls (mu driven to its floor, seen on
            # warm starts); IPOPT's monotone rule from the cold guess has not failed here.
            if self._fallback is None:
                self._fallback = ca.nlpsol("lap_monotone", "ipopt", self._problem,
                                           _ipopt_options(nlp.config, adaptive=False))
            first_status, first_iterations = ipopt_status, iterations
            res, ipopt_status, iterations = self._run(self._fallback, nlp.w0, p)
            if ipopt_status != "Solve_Succeeded":
                raise SolveError(f"lap OCP on {nlp.track.name} at budget {budget:g} did not converge "
                                 f"({first_status} after {first_iterations} adaptive iterations, then the "
                                 f"monotone retry)", status=ipopt_status, iterations=iterations)
            iterations += first_iterations
        elapsed = time.perf_counter() - t_start
        return solution_from_vector(nlp, np.asarray(res["x"]).ravel(), p, ipopt_status=ipopt_status,
                                    iterations=iterations, solve_time_s=elapsed,
                                    lam_w=np.asarray(res["lam_x"]), lam_g=np.asarray(res["lam_g"]))

    def _run(self, solver: ca.Function, x0: np.ndarray, p: np.ndarray) -> tuple[dict, str, int]:
        nlp = self.nlp
        res = solver(x0=x0, p=p, lbx=nlp.lbw, ubx=nlp.ubw, lbg=nlp.lbg, ubg=nlp.ubg)
        raise_if_interrupted()  # CasADi turned a Ctrl-C into a failed solve
        stats = solver.stats()
        return res, str(stats.get("return_status", "unknown")), int(stats.get("iter_count", -1))


def _ipopt_options(cfg: OCPConfig, adaptive: bool) -> dict:
    opts = {
        "ipopt.linear_solver": "mumps",
        "ipopt.tol": cfg.tol,
        "ipopt.max_iter": cfg.max_iter,
        "ipopt.print_level": cfg.print_level,
        "ipopt.sb": "yes",
        "print_time": False,
    }
    if adaptive:
        # Measured on Zandvoort: 20-45 iterations (cold and warm) against the monotone
        # rule's 36-75, same optimum within 1e-6 s; it never needed more than about 60,
        # so a stalled run is cut at adaptive_max_iter and retried with the monotone rule.
        opts.update({"ipopt.mu_strategy": "adaptive", "ipopt.max_iter": min(cfg.adaptive_max_iter, cfg.max_iter)})
    return opts

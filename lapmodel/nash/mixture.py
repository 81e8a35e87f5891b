"""A car's best response to the rival's MIXTURE of lap plans: one NLP per support size.

The car chooses one plan (its states and rates are shared by every pairing, so what it drives
does not depend on which rival plan is drawn) and, for each rival plan j of the support, the
motor/brake split that drives that plan in plan j's wake, with its own energy, force slacks
and eq. 3 intrusion. The objective is the expectation over the rival's mixture of
:func:`lapmodel.nash.plans.priced_objective` with the violations of
:func:`lapmodel.nash.plans.arrival_delay` as elastic slacks: the same formula as the payoff
matrix, so the NLP is always feasible and its optimum, evaluated as a pairing, scores what
the NLP saw (:class:`lapmodel.nash.plans.PairingModel`).

Transcription (trapezoidal on the track grid, periodic v, y, psi, as :mod:`lapmodel.ocp`):

* shared, per node k = 0..N-1: ``v, y, psi, t_{k+1} - t0, F_lat, dv/ds``;
* per rival plan j, per node: ``F_em, F_bf, F_br`` and the relative force excesses
  ``sigma_front, sigma_rear, sigma_motor``; per plan: the energy overrun and the intrusion;
* per rival plan j: ``dv/ds`` of the car model with plan j's drag and downforce factors
  equals the shared ``dv/ds`` (the rates are the plan's, so the pairing evaluation's inverse
  dynamics reproduces the split); friction circles ``<= (1 + sigma)^2``; motor force and
  power ``<= 1 + sigma_motor``; regeneration limit; ``E_j <= budget + overrun_j``;
  bounded eq. 3 margin ``+ intrusion_j >= 0`` at every node.

Parameters: ``t0, budget, |dT/dE|``, and per rival plan ``q_j``, its line ``y`` and times
``t``. One NLP is built per support size and re-solved with new parameters.
"""

from __future__ import annotations

import hashlib
import pickle
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from lapmodel.errors import InputError
from lapmodel.interrupts import raise_if_interrupted
from lapmodel.nash.plans import (
    ENERGY_SLACK,
    FORCE_SLACK,
    MARGIN_SLACK,
    PairingModel,
    Plan,
    arrival_delay,
    priced_objective,
)
from lapmodel.ocp_config import OCPConfig
from lapmodel.vehicle import G

_SHARED_SCALES = np.array([50.0, 5.0, 0.2, 100.0, 2e4, 0.5])
_SPLIT_SCALES = np.array([1e4, 1e4, 1e4, 1.0, 1.0, 1.0])
_OVERRUN_SCALE = 0.01

_SOLVERS: OrderedDict[tuple[str, str], ca.Function] = OrderedDict()
"""IPOPT solvers of this process by (graph, options), the most recent :data:`KEPT_SOLVERS`."""
KEPT_SOLVERS = 24
"""Solvers kept per process: every mode of each support size 1-3 of both cars, twice over."""


@dataclass(frozen=True, eq=False)
class MixtureAnswer:
    """One solve of the best-response NLP."""

    plan: Plan
    success: bool
    status: str
    iterations: int
    objective: float
    """The NLP's objective (expected priced objective plus smoothing), objective units."""
    x: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    time_s: float


class MixtureResponder:
    """Car ``car``'s best-response NLP to a support of ``size`` rival plans (built once)."""

    def __init__(self, pm: PairingModel, car: int, size: int, config: OCPConfig | None = None,
                 max_iter: int | None = None, tol: float | None = None, price_intrusion: bool = True,
                 mu_strategy: str = "monotone") -> None:
        """``mu_strategy`` is IPOPT's barrier update of a solve from a cold start ("monotone" or
        "adaptive"). ``price_intrusion=False`` leaves the car's own eq. 3 intrusion out of its objective
        (a committed Stackelberg leader cannot yield: the follower carries eq. 3)."""
        self.pm, self.car, self.size = pm, car, size
        self.config = config or OCPConfig()
        n, vp, trk = pm.n, pm.vehicle, pm.trk
        ds = np.diff(pm.track.s)
        self.n = n
        S = ca.SX.sym("S", 6, n)
        Us = [ca.SX.sym(f"U{j}", 6, n) for j in range(size)]
        over = ca.SX.sym("over", size)
        intr = ca.SX.sym("intr", size)
        # the delay is a variable with its own equality: inside the tanh of the objective the
        # sum over nodes would make the Hessian dense (every node times every node)
        delay = ca.SX.sym("delay", size)
        t0, budget, dtde = ca.SX.sym("t0"), ca.SX.sym("budget"), ca.SX.sym("dtde")
        q = ca.SX.sym("q", size)
        yr = [ca.SX.sym(f"yr{j}", n) for j in range(size)]
        tr = [ca.SX.sym(f"tr{j}", n + 1) for j in range(size)]
        Z = ca.diag(ca.DM(_SHARED_SCALES)) @ S
        v, y, psi, t_next, f_lat, dvds = (Z[r, :] for r in range(6))
        t_rel = ca.horzcat(ca.DM.zeros(1, 1), t_next)
        t_abs = (t0 + t_rel).T
        X = ca.vertcat(v, y, psi, ca.DM.zeros(2, n))
        trk_dm = ca.DM(trk)
        lat_u = ca.vertcat(ca.DM.zeros(3, n), f_lat)
        rates = pm.model.rates.map(n)(X, lat_u, trk_dm, ca.DM.ones(2, n))
        dtds = rates[3, :]
        half = ca.DM(0.5 * ds).T

        def nxt(row: ca.SX) -> ca.SX:
            return ca.horzcat(row[:, 1:], row[:, 0])

        d_v = (nxt(v) - v - half * (dvds + nxt(dvds))) / _SHARED_SCALES[0]
        d_y = (nxt(y) - y - half * (rates[1, :] + nxt(rates[1, :]))) / _SHARED_SCALES[1]
        d_psi = (nxt(psi) - psi - half * (rates[2, :] + nxt(rates[2, :]))) / _SHARED_SCALES[2]
        d_t = (t_rel[:, 1:] - t_rel[:, :n] - half * (dtds + nxt(dtds))) / _SHARED_SCALES[3]
        g = [ca.vec(ca.vertcat(d_v, d_y, d_psi, d_t))]
        lbg: list[Any] = [np.zeros(4 * n)]
        ubg: list[Any] = [np.zeros(4 * n)]
        tau = ca.DM(pm.weights).T * dtds
        regen_ratio = vp.regen_power_max / vp.motor_power_max
        smooth_w = self.config.control_smoothing * (10.0 / np.median(ds))
        smoothing = ca.sumsqr(nxt(S[4, :]) - S[4, :])
        expected: Any = 0
        energies: Any = 0
        per_rival: list[Any] = []
        for j in range(size):
            U = ca.diag(ca.DM(_SPLIT_SCALES)) @ Us[j]
            drag, down, bounded = pm.interaction(v.T, y.T, t_abs, yr[j], tr[j])
            fac = ca.horzcat(drag, down).T
            u = ca.vertcat(U[0:3, :], f_lat)
            r_j = pm.model.rates.map(n)(X, u, trk_dm, fac)
            grip_f, grip_r, power = pm.model.limits.map(n)(X, u, trk_dm, fac)
            sig_f, sig_r, sig_m = U[3, :], U[4, :], U[5, :]
            g += [((r_j[0, :] - dvds) / _SHARED_SCALES[5]).T,
                  (grip_f - (1 + FORCE_SLACK + sig_f) ** 2).T, (grip_r - (1 + FORCE_SLACK + sig_r) ** 2).T,
                  (U[0, :] / vp.drive_force_max - sig_m).T, (power - sig_m).T, power.T]
            lbg += [np.zeros(n), np.full(n, -np.inf), np.full(n, -np.inf), np.full(n, -np.inf),
                    np.full(n, -np.inf), np.full(n, -regen_ratio)]
            ubg += [np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 1 + FORCE_SLACK), np.full(n, 1 + FORCE_SLACK),
                    np.full(n, np.inf)]
            energy = ca.dot(ca.DM(pm.weights), r_j[4, :].T)
            g += [(energy - budget - ENERGY_SLACK - _OVERRUN_SCALE * over[j]) / 0.1, bounded + MARGIN_SLACK + intr[j]]
            lbg += [[-np.inf], np.zeros(n)]
            ubg += [[0.0], np.full(n, np.inf)]
            excess_time = ca.sum2(tau * (sig_f + sig_r + sig_m))
            g.append(delay[j] - arrival_delay(_OVERRUN_SCALE * over[j], excess_time, dtde))
            lbg.append([0.0])
            ubg.append([0.0])
            expected += q[j] * priced_objective(t0 + t_next[0, n - 1], t0, tr[j][n], delay[j],
                                                intr[j] if price_intrusion else 0.0, pm.params, tanh=ca.tanh)
            energies += q[j] * energy
            per_rival.append(energy)
            smoothing += q[j] * ca.sumsqr(nxt(Us[j][0:3, :]) - Us[j][0:3, :])
        # the car model's small terms, weighted like its lap time (lapmodel.lap_game)
        extra = (100.0 / pm.params.w_pos) * (smooth_w * smoothing + self.config.energy_weight * energies)
        self.x = ca.vertcat(ca.vec(S), *[ca.vec(U) for U in Us], over, intr, delay)
        self.p = ca.vertcat(t0, budget, dtde, q, *yr, *tr)
        self.g = ca.vertcat(*g)
        self._pieces = g
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.f = expected + extra
        self.lbx, self.ubx = self._bounds()
        self.f_fun = ca.Function("f", [self.x, self.p], [self.f])
        self.energy_fun = ca.Function("energy", [self.x, self.p], [ca.vertcat(*per_rival)])
        """Energy used against each rival plan (fraction of capacity), as the NLP counts it."""
        self._nlp = {"x": self.x, "p": self.p, "f": self.f, "g": self.g}
        # the single-car transcription's IPOPT settings unless the caller gives its own
        self._max_iter = self.config.max_iter if max_iter is None else max_iter
        self._tol = self.config.tol if tol is None else tol
        if mu_strategy not in ("monotone", "adaptive"):
            raise InputError(f"mu_strategy: must be 'monotone' or 'adaptive', got {mu_strategy!r}")
        self._mu_strategy = mu_strategy
        self._solvers: dict[str, ca.Function] = {}
        self._derivs: dict[str, ca.Function] | None = None
        # what the NLP's graph is made of: a responder of another lap case (gap, budgets) on the
        # same circuit, car and settings has the same graph, and its solvers serve this one
        self._graph_key = hashlib.sha256(pickle.dumps(
            (pm.track, pm.vehicle, pm.params, pm.slipstream, self.config, car, size, price_intrusion),
            protocol=5)).hexdigest()

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        n, vp, cfg, track = self.n, self.pm.vehicle, self.config, self.pm.track
        half = 0.5 * vp.width + cfg.edge_margin
        lo, hi = np.empty((6, n)), np.empty((6, n))
        lo[0], hi[0] = cfg.v_min, cfg.v_max
        lo[1], hi[1] = -(track.width_right[:n] - half), track.width_left[:n] - half
        lo[2], hi[2] = -cfg.psi_max, cfg.psi_max
        lo[3], hi[3] = 0.0, np.inf
        lo[4], hi[4] = -4.0 * vp.mass * G, 4.0 * vp.mass * G
        lo[5], hi[5] = -10.0, 10.0
        slo, shi = np.empty((6, n)), np.empty((6, n))
        # the motor's upper limit is priced (sigma_motor), so its bound only keeps the NLP sane
        slo[0], shi[0] = -vp.regen_force_max, 2.0 * vp.drive_force_max
        slo[1:3], shi[1:3] = 0.0, cfg.brake_force_max
        slo[3:6], shi[3:6] = 0.0, 1.0
        lower = [(lo / _SHARED_SCALES[:, None]).ravel(order="F")]
        upper = [(hi / _SHARED_SCALES[:, None]).ravel(order="F")]
        for _ in range(self.size):
            lower.append((slo / _SPLIT_SCALES[:, None]).ravel(order="F"))
            upper.append((shi / _SPLIT_SCALES[:, None]).ravel(order="F"))
        lower += [np.zeros(self.size), np.zeros(self.size), np.zeros(self.size)]
        upper += [np.full(self.size, 10.0), np.full(self.size, 2.0), np.full(self.size, 1e3)]
        return np.concatenate(lower), np.concatenate(upper)

    def p_value(self, rivals: list[Plan], probs: np.ndarray) -> np.ndarray:
        """Numeric parameters for this car against ``rivals`` with probabilities ``probs``."""
        i = self.car
        t0 = self.pm.t0[i]
        return np.concatenate([[t0, self.pm.budgets[i], self.pm.dtde[i]], probs,
                               *[r.y for r in rivals], *[r.t for r in rivals]])

    def start_from(self, plan: Plan, rivals: list[Plan]) -> np.ndarray:
        """A primal start: ``plan``'s states and rates, and against each rival the split,
        slacks, overrun and intrusion of the pairing evaluation (a point of the NLP)."""
        t0 = plan.t[0]
        shared = np.vstack([plan.v, plan.y, plan.psi, plan.t[1:] - t0, plan.f_lat, plan.dvds])
        parts = [(shared / _SHARED_SCALES[:, None]).ravel(order="F")]
        over, intr, delay = [], [], []
        for rival in rivals:
            out = self.pm.car_outcome(plan, rival)
            split = np.vstack([out.f_em, out.f_brake_f, out.f_brake_r, np.maximum(out.excess - FORCE_SLACK, 0.0)])
            parts.append((split / _SPLIT_SCALES[:, None]).ravel(order="F"))
            over.append(max(0.0, out.overrun - ENERGY_SLACK) / _OVERRUN_SCALE)
            intr.append(max(0.0, out.intrusion - MARGIN_SLACK))
            delay.append(out.delay_s)
        x0 = np.concatenate(parts + [np.asarray(over), np.asarray(intr), np.asarray(delay)])
        return np.clip(x0, self.lbx, self.ubx)

    def plan_of(self, x: np.ndarray, t0: float, label: str) -> Plan:
        """The plan (shared part) of a solution vector."""
        n = self.n
        shared = np.asarray(x[:6 * n]).reshape((6, n), order="F") * _SHARED_SCALES[:, None]
        t = np.concatenate([[t0], t0 + shared[3]])
        return Plan(self.car, label, shared[0].copy(), shared[1].copy(), shared[2].copy(), t,
                    shared[4].copy(), shared[5].copy())

    def derivatives(self) -> dict[str, ca.Function]:
        """The NLP's gradient, constraint Jacobian and Lagrangian Hessian, built once and
        shared by the solvers of every mode.

        The Jacobian is taken one constraint block at a time: over the whole of ``g`` the
        dense rows (energy, delay) and the measurement-point margins make CasADi's colouring
        several times slower than the blocks' sum.
        """
        if self._derivs is None:
            x, p = self.x, self.p
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", self.g.shape[0])
            jac = ca.vertcat(*[ca.jacobian(piece, x) for piece in self._pieces])
            hess, _ = ca.hessian(lam_f * self.f + ca.dot(lam_g, self.g), x)
            self._derivs = {
                "grad_f": ca.Function("nlp_grad_f", [x, p], [self.f, ca.gradient(self.f, x)],
                                      ["x", "p"], ["f", "grad_f_x"]),
                "jac_g": ca.Function("nlp_jac_g", [x, p], [self.g, jac], ["x", "p"], ["g", "jac_g_x"]),
                "hess_lag": ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [ca.triu(hess)],
                                        ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
            }
        return self._derivs

    def ipopt_options(self, mode: str) -> dict[str, Any]:
        """IPOPT's options in ``mode``: "warm" (from multipliers), "local" (refine) or "cold"."""
        ipopt: dict[str, Any] = {"tol": self._tol, "max_iter": self._max_iter, "print_level": 0,
                                 "linear_solver": "mumps", "sb": "yes"}
        if mode == "warm":
            ipopt.update({"warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                          "warm_start_mult_bound_push": 1e-9, "mu_init": 1e-6})
        elif mode == "cold":
            ipopt["mu_strategy"] = self._mu_strategy
        elif mode == "local":
            # a small barrier and bound push keep IPOPT near a start that is nearly optimal
            ipopt.update({"mu_init": 1e-4, "bound_push": 1e-8, "bound_frac": 1e-8})
        return ipopt

    def _solver(self, mode: str) -> ca.Function:
        if mode not in self._solvers:
            options = self.ipopt_options(mode)
            key = (self._graph_key, repr(sorted(options.items())))
            # generating the derivatives and the solver costs 1.4-4.2 s a support size at ds 20;
            # the lap cases of a dataset or a gate share them, parameters and bounds are inputs
            if key not in _SOLVERS:
                _SOLVERS[key] = ca.nlpsol(f"mix_{'AB'[self.car]}{self.size}_{mode}", "ipopt", self._nlp,
                                          {"ipopt": options, "print_time": False, **self.derivatives()})
            _SOLVERS.move_to_end(key)
            while len(_SOLVERS) > KEPT_SOLVERS:
                _SOLVERS.popitem(last=False)
            self._solvers[mode] = _SOLVERS[key]
        return self._solvers[mode]

    def solve(self, rivals: list[Plan], probs: np.ndarray, x0: np.ndarray, label: str,
              lam: tuple[np.ndarray, np.ndarray] | None = None, local: bool = False) -> MixtureAnswer:
        """Solve from ``x0``: warm when multipliers ``lam = (lam_g, lam_x)`` are given, else
        with a small barrier (``local``, to refine a good start) or IPOPT's default (to explore)."""
        p = self.p_value(rivals, probs)
        args = {"x0": np.clip(x0, self.lbx, self.ubx), "p": p, "lbx": self.lbx, "ubx": self.ubx,
                "lbg": self.lbg, "ubg": self.ubg}
        if lam is not None:
            args.update({"lam_g0": lam[0], "lam_x0": lam[1]})
        solver = self._solver("warm" if lam is not None else "local" if local else "cold")
        start = time.perf_counter()
        sol = solver(**args)
        raise_if_interrupted()  # CasADi turned a Ctrl-C or SIGTERM into a failed solve
        stats = solver.stats()
        x = np.asarray(sol["x"]).ravel()
        return MixtureAnswer(self.plan_of(x, float(p[0]), label), bool(stats["success"]),
                             str(stats["return_status"]), int(stats["iter_count"]), float(sol["f"]), x,
                             np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel(),
                             time.perf_counter() - start)

"""The two-car lap as a Stackelberg game: the car ahead commits to its lap, the car behind answers.

Where the cars meet the open-loop lap game has no pure Nash equilibrium, and a mixed one over
lap plans does not settle (docs/nash.md). The race already has the information structure of
a leader-follower game: the car ahead at the line commits, the car behind sees it and answers
(eq. 3 puts the duty to avoid contact on the car behind; the paper's race-level design, "the
follower continuously observes the leader"). Here:

* the **leader** is the car ahead at the line at the lap's start: B when ``gap < 0`` (``gap =
  t_B - t_A``), A when ``gap > 0``, A at ``gap == 0``;
* a **commitment** is a lap plan of the leader (:class:`lapmodel.nash.plans.Plan`);
* the follower's **answer** is its own problem of the game against that plan held fixed:
  slipstream both ways, eq. 3 with its own Delta p, Problem 1's objective, violations priced as
  :mod:`lapmodel.nash.plans` prices them (:class:`MixtureResponder` with a support of one), the
  best of :data:`FOLLOWER_STARTS` and of its answers to the best other commitments;
* every comparison is in seconds of lap-time equivalent, :class:`PairingModel`'s ``cost_s``;
  the leader's value leaves its own eq. 3 intrusion unpriced (reported, not gated): a committed
  leader cannot yield;
* the leader's **robust commitments** are its best responses to the set of follower answers
  seen so far, uniform weights (:class:`MixtureResponder` over k plans, intrusion unpriced),
  from its incumbent and its single-car lap; each is answered again with the follower's full
  multistart by :func:`lapmodel.nash.stackelberg.solve_stackelberg`.

The certificate's fresh starts (:meth:`LapStackelberg.follower_answers` and
:meth:`LapStackelberg.leader_commitments` with ``fresh >= 1``) are the single-car lap's states
perturbed as :mod:`lapmodel.nash.check` perturbs a start (a new seed for each certificate) and
lines moved sideways by offsets the solve's own starts do not use. No single-level KKT refinement is
offered for the lap (the follower's KKT rows at ds 20 would double an NLP of ~2600 variables).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from lapmodel.errors import InputError
from lapmodel.lapsolution import LapSolution
from lapmodel.nash.lap_game import GameParams, check_budgets, load_game_params
from lapmodel.nash.lap_oracle import frontier_slopes
from lapmodel.nash.mixture import MixtureAnswer, MixtureResponder
from lapmodel.nash.oracle import Candidate
from lapmodel.nash.plans import (
    INTRUSION_PRICE,
    MARGIN_SLACK,
    CarOutcome,
    Pairing,
    PairingModel,
    Plan,
    plan_from_solution,
)
from lapmodel.nash.stackelberg import (
    StackelbergOptions,
    StackelbergRound,
    StackelbergSolution,
    solve_stackelberg,
)
from lapmodel.ocp import LapOCP
from lapmodel.ocp_config import OCPConfig
from lapmodel.track.circuit import Track
from lapmodel.vehicle import VehicleParams

log = logging.getLogger(__name__)

FOLLOWER_STARTS = (("own_lap", 1.0), ("own_lap", -1.0), ("own_lap", 0.0), ("leader_line", 1.0),
                   ("leader_line", -1.0))
"""The follower's recorded starts: (whose lap, lateral offset in units of game.toml's
``follower_offset_m``, + is left): its single-car lap to either side and straight, and the
committed plan's own line to either side (a start already in the tow). As
:data:`lapmodel.nash.follower.BEST_OF_STARTS`, with the leader's line the committed plan's."""


COLD_MU_STRATEGY = "adaptive"
"""IPOPT's barrier update for the game's solves from a cold start. On the lap dataset's first test
sample at ds 20 it halved the iterations of the leader's robust commitments (171 and 224 against
355 and 344, from its single-car line 0.4 m to either side) and reached a lower objective; on its
third, the follower's answers to the leader's single-car lap came out the same to 0.001 s in 0.8
times the CPU (its fresh answers in 0.5 times)."""


def leader_of(gap: float) -> int:
    """The car ahead at the line: 1 (B) when ``gap = t_B - t_A < 0``, else 0 (A; also at 0)."""
    return 1 if gap < 0 else 0


def leader_cost(out: CarOutcome, params: GameParams) -> float:
    """The leader's cost_s without its own eq. 3 price (a committed leader cannot yield)."""
    return out.cost_s - params.w_pos * INTRUSION_PRICE * max(0.0, out.intrusion - MARGIN_SLACK)


class LapStackelberg:
    """:class:`lapmodel.nash.stackelberg.StackelbergGame` of one lap case (gap, budgets)."""

    def __init__(self, track: Track, vehicle: VehicleParams, gap: float, energy_a: float, energy_b: float,
                 params: GameParams | None = None, slipstream: bool = True, config: OCPConfig | None = None,
                 extra_follower_starts: dict[str, Plan] | None = None,
                 extra_commitments: dict[str, Plan] | None = None) -> None:
        check_budgets((("energy_a", energy_a), ("energy_b", energy_b)))
        if isinstance(gap, bool) or not isinstance(gap, int | float) or not np.isfinite(gap):
            raise InputError(f"gap: must be a finite number of seconds, got {gap!r}")
        if extra_commitments and "single-car" in extra_commitments:
            raise InputError("extra_commitments: 'single-car' names the leader's own lap; give the plan another name")
        start = time.perf_counter()
        self.params = params or load_game_params()
        self.config = config or OCPConfig()
        self.track, self.vehicle = track, vehicle
        self.gap, self.budgets = float(gap), (float(energy_a), float(energy_b))
        self.leader = leader_of(self.gap)
        self.follower = 1 - self.leader
        ocp = LapOCP(track, vehicle, self.config)
        self.free: tuple[LapSolution, LapSolution] = (ocp.solve(energy_a), ocp.solve(energy_b))
        self.dtde = frontier_slopes(self.free, self.config)
        self.pm = PairingModel(track, vehicle, self.params, slipstream, self.gap, self.budgets, self.dtde)
        self.single = tuple(plan_from_solution(f, i, track, vehicle, "single-car", t0=self.pm.t0[i])
                            for i, f in enumerate(self.free))
        self.extra_follower_starts = dict(extra_follower_starts or {})
        self.extra_commitments = dict(extra_commitments or {})
        self._follower_nlp = MixtureResponder(self.pm, self.follower, 1, self.config, self.params.max_iter,
                                              mu_strategy=COLD_MU_STRATEGY)
        self._leader_nlps: dict[int, MixtureResponder] = {}
        self._pairs: dict[tuple[int, int], Pairing] = {}
        self._keep: list[Plan] = []
        self._nlp: dict[int, tuple[float, float]] = {}
        """Per follower answer (by id): the NLP's own lap time and energy."""
        self.setup_time_s = time.perf_counter() - start

    # -- pairings ---------------------------------------------------------------------------
    def pairing(self, commitment: Plan, answer: Plan) -> Pairing:
        """The evaluated pairing of a leader plan and a follower plan (cached)."""
        key = (id(commitment), id(answer))
        if key not in self._pairs:
            self._keep += [commitment, answer]
            a, b = (commitment, answer) if self.leader == 0 else (answer, commitment)
            self._pairs[key] = self.pm.evaluate(a, b)
        return self._pairs[key]

    def costs(self, commitment: Plan, answer: Plan) -> tuple[float, float]:
        """(leader's cost without its eq. 3 price, follower's cost_s), seconds."""
        pair = self.pairing(commitment, answer)
        return leader_cost(pair.cars[self.leader], self.params), pair.cars[self.follower].cost_s

    def violation(self, commitment: Plan, answer: Plan) -> float:
        """The follower's largest violation (energy overrun, force excess, eq. 3 intrusion)."""
        return self.pairing(commitment, answer).cars[self.follower].violation

    def same(self, a: Plan, b: Plan) -> bool:
        """Plans of one car within the ibr node tolerances of each other."""
        return a.car == b.car and a.distance(b) < 1.0

    def nlp_figures(self, answer: Plan) -> tuple[float, float] | None:
        """The follower NLP's own (lap time, energy) of an answer it produced."""
        return self._nlp.get(id(answer))

    # -- starts -----------------------------------------------------------------------------
    def _moved(self, plan: Plan, car: int, offset_m: float, label: str) -> Plan:
        """``plan``'s line ``offset_m`` to the left, as a start of ``car`` (its clock at ``car``'s
        start time)."""
        shift = self.pm.t0[car] - plan.t[0]
        return dataclasses.replace(plan, car=car, label=label, y=plan.y + offset_m, t=plan.t + shift)

    def _perturbed(self, mr: MixtureResponder, car: int, rivals: list[Plan], seed: int) -> np.ndarray:
        """The single-car lap's states perturbed as check.py perturbs a start, the rest of the
        start (force split, slacks, delay against each rival) evaluated at the perturbed plan."""
        x0 = mr.start_from(self.single[car], rivals)
        k = 6 * mr.n
        noise = np.random.default_rng([seed, car]).normal(0.0, self.params.perturbation, k)
        # noise on the splits too leaves them inconsistent with the states, one set per rival:
        # against three answers the leader's NLP then ran out of iterations from every seed tried
        shared = np.clip(x0[:k] + noise, mr.lbx[:k], mr.ubx[:k])
        return mr.start_from(mr.plan_of(shared, self.pm.t0[car], f"perturbed {seed}"), rivals)

    # -- the follower -----------------------------------------------------------------------
    def _answer(self, commitment: Plan, label: str, x0: np.ndarray, local: bool = False) -> Candidate:
        mr = self._follower_nlp
        ans: MixtureAnswer = mr.solve([commitment], np.ones(1), x0, label, local=local)
        log.debug("follower %s against %s, start %s: %s after %d iterations, %.1f s", "AB"[self.follower],
                  commitment.label, label, ans.status, ans.iterations, ans.time_s)
        if ans.success:
            p = mr.p_value([commitment], np.ones(1))
            # the NLP's arrival: the plan's lap plus its priced delay (the last variable)
            self._nlp[id(ans.plan)] = (ans.plan.lap_time_s + float(ans.x[-1]),
                                       float(np.asarray(mr.energy_fun(ans.x, p)).ravel()[0]))
            self._keep.append(ans.plan)
        return Candidate(ans.plan, label, ans.success, ans.status)

    def follower_answers(self, commitment: Plan, fresh: int) -> list[Candidate]:
        """The follower's answers from :data:`FOLLOWER_STARTS` (``fresh == 0``, with any extra
        starts given), or from the ``fresh``-th set of fresh starts."""
        mr, f, off = self._follower_nlp, self.follower, self.params.follower_offset_m
        starts: dict[str, tuple[np.ndarray, bool]] = {}
        if fresh == 0:
            for whose, k in FOLLOWER_STARTS:
                base = self.single[f] if whose == "own_lap" else commitment
                plan = self._moved(base, f, k * off, f"{whose}{k * off:+.1f}m")
                starts[plan.label] = (mr.start_from(plan, [commitment]), False)
            for name, plan in self.extra_follower_starts.items():
                starts[name] = (mr.start_from(self._moved(plan, f, 0.0, name), [commitment]), True)
        else:
            starts[f"perturbed {fresh}"] = (self._perturbed(mr, f, [commitment], fresh), False)
            for sign in (1.0, -1.0):
                k = sign * (1.0 + 0.5 * fresh)   # offsets the recorded starts (+-1) never use
                plan = self._moved(commitment, f, k * off, f"leader_line{k * off:+.1f}m")
                starts[plan.label] = (mr.start_from(plan, [commitment]), False)
        return [self._answer(commitment, name, x0, local) for name, (x0, local) in starts.items()]

    def answers_from(self, commitment: Plan, starts: list[Plan]) -> list[Candidate]:
        """The follower's answers started (refining, a small barrier) from its answers to
        other commitments."""
        mr = self._follower_nlp
        return [self._answer(commitment, f"answer to {p.label}", mr.start_from(p, [commitment]), local=True)
                for p in starts]

    # -- the leader -------------------------------------------------------------------------
    def _leader_nlp(self, size: int) -> MixtureResponder:
        if size not in self._leader_nlps:
            self._leader_nlps[size] = MixtureResponder(self.pm, self.leader, size, self.config, self.params.max_iter,
                                                       price_intrusion=False, mu_strategy=COLD_MU_STRATEGY)
        return self._leader_nlps[size]

    def initial_commitments(self) -> list[Candidate]:
        """The leader's single-car lap, and any extra commitments given (each on the leader's
        clock: the dynamics do not depend on absolute time, so a plan of another lap case,
        a neighbouring gap's say, is a commitment here too)."""
        extra = [Candidate(self._moved(plan, self.leader, 0.0, name), name, True)
                 for name, plan in self.extra_commitments.items()]
        return [Candidate(self.single[self.leader], "single-car", True), *extra]

    def leader_commitments(self, answers: list[Plan], incumbent: Plan, fresh: int) -> list[Candidate]:
        """The leader's best responses to the uniform mixture of ``answers``: from its incumbent
        (refining) and its single-car lap (``fresh == 0``), or from a perturbed single-car lap and
        its single-car line moved to either side by offsets no other start uses."""
        lead, off = self.leader, self.params.follower_offset_m
        mr = self._leader_nlp(len(answers))
        probs = np.full(len(answers), 1.0 / len(answers))
        starts: list[tuple[str, np.ndarray, bool]] = []
        if fresh == 0:
            starts.append((f"robust to {len(answers)} from the incumbent", mr.start_from(incumbent, answers), True))
            starts.append((f"robust to {len(answers)} from the single-car lap",
                           mr.start_from(self.single[lead], answers), False))
        else:
            starts.append((f"fresh {fresh}: robust to {len(answers)} from a perturbed single-car lap",
                           self._perturbed(mr, lead, answers, 1000 + fresh), False))
            for sign in (1.0, -1.0):
                k = sign * 0.5 * fresh
                plan = self._moved(self.single[lead], lead, k * off, "moved")
                starts.append((f"fresh {fresh}: robust to {len(answers)} from the single-car line {k * off:+.1f} m",
                               mr.start_from(plan, answers), False))
        out = []
        for label, x0, local in starts:
            ans = mr.solve(answers, probs, x0, label, local=local)
            log.debug("leader %s, %d answers, start %s: %s after %d iterations, %.1f s", "AB"[lead], len(answers),
                      label, ans.status, ans.iterations, ans.time_s)
            out.append(Candidate(ans.plan, label, ans.success, ans.status))
        return out

    def refine(self, commitment: Plan, answer: Plan) -> list[Candidate]:
        """None for the lap (module docstring)."""
        return []


@dataclass(frozen=True, eq=False)
class LapStackelbergSolution:
    """A Stackelberg equilibrium of one lap case and what the command reports."""

    game: LapStackelberg
    solution: StackelbergSolution

    @property
    def status(self) -> str:
        """"solved" when the certificate holds, else "unverified"."""
        return self.solution.status

    @property
    def pairing(self) -> Pairing:
        """The committed plan paired with the answer that counts."""
        best = self.solution.best
        return self.game.pairing(best.commitment, best.answer.answer)

    def plans(self) -> tuple[Plan, Plan]:
        """(A's plan, B's plan) of the equilibrium."""
        best = self.solution.best
        lead, follow = best.commitment, best.answer.answer
        return (lead, follow) if self.game.leader == 0 else (follow, lead)

    def summary(self) -> dict[str, Any]:
        """The JSON object of ``racesim lap nash --method stackelberg --json``."""
        g, sol, best = self.game, self.solution, self.solution.best
        pair, cert = self.pairing, sol.certificate
        single = next(e for e in sol.pool if e.origin == "single-car")
        nlp = g.nlp_figures(best.answer.answer)
        reached, counted = best.reached_by
        names = "AB"
        violations = {}
        plans = self.plans()
        for role, car in (("leader", g.leader), ("follower", g.follower)):
            c = pair.cars[car]
            violations[role] = {"car": names[car], "energy_overrun": c.overrun, "force_excess": c.force_excess,
                                "ellipse_intrusion": c.intrusion, "delay_s": c.delay_s,
                                "excess_time_s": c.excess_time_s, "dT_dE_s": g.dtde[car],
                                "plan_lap_time_s": plans[car].lap_time_s}
        return {
            "status": sol.status, "method": "stackelberg", "slipstream": g.pm.slipstream,
            "leader": names[g.leader], "gap_start_s": g.gap, "gap_end_s": pair.gap_end_s,
            # the car that led at the line is behind at the next: A leads (gap >= 0) and t_B < t_A, or B and t_B > t_A
            "order_change": bool(pair.gap_end_s < 0 if g.leader == 0 else pair.gap_end_s > 0),
            "lap_time_s": [c.lap_time_s for c in pair.cars], "energy_used": [c.energy_used for c in pair.cars],
            "free_air_lap_time_s": [f.lap_time_s for f in g.free],
            "free_air_energy_used": [f.energy_used for f in g.free], "energy_budget": list(g.budgets),
            "follower_regret_s": cert.follower_regret_s, "leader_gain_best_s": cert.leader_gain_best_s,
            "leader_value_s": best.value, "leader_value_optimistic_s": best.value_optimistic,
            "leader_value_single_car_s": single.value, "follower_cost_s": best.answer.follower_cost,
            "follower_answer_start": best.answer.start, "commitment": best.origin,
            "follower_answers_at_best": reached, "follower_answers": counted,
            "tie_window_s": sol.options.tie_window, "violations": violations,
            "follower_violation": cert.violation,
            "answer_nlp": {"lap_time_s": nlp[0], "energy_used": nlp[1]} if nlp else None,
            "rounds": sol.rounds, "pool_size": len(sol.pool),
            "pool": [{"id": f"{names[g.leader]}{e.id}", "origin": e.origin, "leader_value_s": e.value,
                      "leader_value_optimistic_s": e.value_optimistic, "lap_time_s": e.commitment.lap_time_s,
                      "answers": len(e.answers)} for e in sol.pool],
            "certificate": {"fresh_answers": [{"start": n, "follower_cost_s": c} for n, c in cert.fresh_answers],
                            "fresh_commitments": [{"origin": n, "leader_value_s": v} for n, v in cert.fresh_commitments]},
            "history": [round_entry(r) for r in sol.history],
            "setup_time_s": g.setup_time_s, "loop_time_s": sol.solve_time_s, "loop_cpu_time_s": sol.cpu_time_s,
            "solve_time_s": g.setup_time_s + sol.solve_time_s,
        }


def round_entry(r: StackelbergRound) -> dict[str, Any]:
    """One round as JSON."""
    return {"round": r.round, "kind": r.kind, "best_value_s": r.best_value, "pool_size": r.pool_size,
            "candidates": [{"origin": o, "leader_value_s": v} for o, v in r.candidates],
            "time_s": r.time_s, "cpu_s": r.cpu_s}


def solve_lap_stackelberg(track: Track, vehicle: VehicleParams, gap: float, energy_a: float, energy_b: float, *,
                          params: GameParams | None = None, slipstream: bool = True,
                          options: StackelbergOptions | None = None,
                          extra_follower_starts: dict[str, Plan] | None = None,
                          extra_commitments: dict[str, Plan] | None = None,
                          progress: Callable[[StackelbergRound], None] | None = None,
                          config: OCPConfig | None = None) -> LapStackelbergSolution:
    """The Stackelberg equilibrium of one flying lap of cars A and B (module docstring).

    Args:
        track: the circuit grid.
        vehicle: the car of both teams.
        gap: t_B - t_A at the line, s (-0.2: B leads by 0.2 s and commits).
        energy_a, energy_b: budgets, fractions of battery capacity in (0, 1].
        params: game constants (game.toml by default; its nash_tol_s is the certificate's tolerance).
        slipstream: the aerodynamic interaction (collision avoidance stays either way).
        options: the loop's settings (tolerance from ``params`` by default).
        extra_follower_starts: more named starts of the follower (e.g. another method's answer).
        extra_commitments: more named plans in the leader's initial pool beside its single-car
            lap, each answered with the follower's full multistart (e.g. the commitment of a
            neighbouring lap case: experiments/neighbour_commitment.py).
        progress: called with each round's record.
        config: the transcription's and IPOPT's settings of every solve (default OCPConfig()).

    Raises:
        InputError: a bad gap or budget.
        StackelbergError: the follower's answer failed from every start.
        SolveError: a single-car lap did not converge.
    """
    params = params or load_game_params()
    game = LapStackelberg(track, vehicle, gap, energy_a, energy_b, params, slipstream, config,
                          extra_follower_starts=extra_follower_starts, extra_commitments=extra_commitments)
    opts = options or StackelbergOptions(tol=params.nash_tol_s, tie_window=params.nash_tol_s)
    return LapStackelbergSolution(game, solve_stackelberg(game, opts, progress))


__all__ = ["COLD_MU_STRATEGY", "FOLLOWER_STARTS", "LapStackelberg", "LapStackelbergSolution", "leader_of",
           "solve_lap_stackelberg"]

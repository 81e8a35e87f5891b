"""Stackelberg equilibria of two-player games: the leader commits, the follower answers.

The leader chooses a strategy ``c`` (a *commitment*); the follower sees it and answers with
its best response ``y*(c)``, found by a local solver from a named list of starts. An answer
that breaks the follower's constraints (violation above ``violation_tol``) is not an answer
while a feasible one exists: its priced violation smooths the solver's problem, and a price
can make an answer that breaks eq. 3 look cheaper than every answer that keeps it. Among the
feasible answers within ``tie_window`` of the follower's best cost, the one worst for the
leader counts (ties go against the leader, the pessimistic rule). The leader's *value* of ``c`` is
its cost against that answer; a Stackelberg equilibrium is a commitment of least value with
its answer (von Stackelberg 1934; on a finite set of commitments one always exists).

:func:`solve_stackelberg` searches a growing pool of commitments:

1. the game's starting commitments (for the lap: the leader's single-car lap), each answered;
2. each round, *robust commitments*: the leader's best responses to the set of follower
   answers seen so far (not to the latest alone, which rebuilds the matching game of the
   open-loop Nash lap, docs/nash.md), and, where the game offers it, a single-level
   refinement with the follower's KKT conditions as constraints; each candidate is answered
   again with the follower's full multistart, so a gain counts only as the follower's real
   answer confirms it;
3. when no candidate improves the best value by more than ``tol``, the **certificate**:
   ``follower_regret_s``, how much the follower's best answer from fresh starts (starts the
   solve did not use) beats the answer used, and ``leader_gain_best_s``, the largest gain of
   at least three fresh commitments from distinct starts (``min_fresh_commitments`` of them
   converged), each answered with the full multistart. Both must be at most ``tol``, and the
   answer's violation at most ``violation_tol``; a certificate that fails feeds what it found back into the pool and
   the search goes on, up to ``max_rounds``.

It certifies what local solvers can: the follower's answer is as good as its starts find,
and the leader's commitment is the best of its pool and of the fresh candidates. It is not
a global bilevel optimum. Any game that implements :class:`StackelbergGame` uses this loop:
the toy games of the tests (:mod:`lapmodel.nash.nlp_stackelberg`) and the two-car lap
(:mod:`lapmodel.nash.lap_stackelberg`). Costs are minimised.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from lapmodel.errors import InputError, SolveError
from lapmodel.nash.oracle import Candidate


class StackelbergGame(Protocol):
    """A leader-follower game: commitments, the follower's answers and both costs."""

    def initial_commitments(self) -> list[Candidate]:
        """The leader's starting commitments (e.g. its single-player optimum)."""

    def follower_answers(self, commitment: Any, fresh: int) -> list[Candidate]:
        """The follower's answers to ``commitment`` from its recorded starts (``fresh == 0``),
        or from the k-th set of starts the solve has not used (``fresh >= 1``)."""

    def answers_from(self, commitment: Any, starts: list[Any]) -> list[Candidate]:
        """The follower's answers to ``commitment`` started from its answers ``starts`` to
        other commitments."""

    def costs(self, commitment: Any, answer: Any) -> tuple[float, float]:
        """(leader's cost, follower's cost) of the pairing."""

    def leader_commitments(self, answers: list[Any], incumbent: Any, fresh: int) -> list[Candidate]:
        """The leader's robust best responses to the set ``answers``, from several starts
        (``fresh >= 1``: at least three starts the solve has not used)."""

    def refine(self, commitment: Any, answer: Any) -> list[Candidate]:
        """Single-level refinements of a pairing (may be empty)."""

    def violation(self, commitment: Any, answer: Any) -> float:
        """The follower's largest constraint violation in the pairing."""

    def same(self, a: Any, b: Any) -> bool:
        """Whether two commitments, or two answers, are the same strategy."""


@dataclass(frozen=True)
class StackelbergOptions:
    """Settings of the search (costs in the game's units: seconds for the lap).

    Attributes:
        tol: largest regret and gain a certified equilibrium may have.
        tie_window: follower answers within this of its best are ties (the leader gets the worst).
        max_rounds: rounds of robust commitments before giving up.
        max_answers: at most this many follower answers (the best commitments') in a robust
            commitment's set.
        violation_tol: largest violation of the follower's answer in a certified equilibrium.
        min_fresh_commitments: fewest fresh commitments that must converge for the leader's gain
            to count (fewer: the certificate fails and the search goes on).
    """

    tol: float = 0.01
    tie_window: float = 0.01
    max_rounds: int = 6
    max_answers: int = 3
    violation_tol: float = 1e-4
    min_fresh_commitments: int = 3

    def __post_init__(self) -> None:
        for name in ("tol", "tie_window", "violation_tol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
                raise InputError(f"stackelberg: {name}: must be a number >= 0, got {value!r}")
        for name in ("max_rounds", "max_answers", "min_fresh_commitments"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError(f"stackelberg: {name}: must be an integer >= 1, got {value!r}")


@dataclass(frozen=True, eq=False)
class Scored:
    """One follower answer to a commitment, with both costs."""

    answer: Any
    start: str
    leader_cost: float
    follower_cost: float
    violation: float = 0.0
    """The follower's largest constraint violation in the pairing."""


@dataclass(frozen=True, eq=False)
class Entry:
    """A commitment of the pool with its answers and values."""

    id: int
    commitment: Any
    origin: str
    answers: tuple[Scored, ...]
    """The successful answers, from every start tried so far."""
    failed_starts: tuple[str, ...]
    tie_window: float
    violation_tol: float = math.inf
    started_from: tuple[Any, ...] = ()
    """The answers to other commitments it was answered from (the same start gives the same
    answer, so none is tried twice)."""

    @property
    def ok(self) -> bool:
        """Whether the follower answered at all."""
        return bool(self.answers)

    @property
    def feasible(self) -> bool:
        """Whether some answer keeps the follower's constraints (to ``violation_tol``)."""
        return any(a.violation <= self.violation_tol for a in self.answers)

    def _counted(self) -> list[Scored]:
        # the feasible answers, or all of them when none is: then the entry's answer is infeasible
        return [a for a in self.answers if a.violation <= self.violation_tol] or list(self.answers)

    def _ties(self) -> list[Scored]:
        pool = self._counted()
        best = min(a.follower_cost for a in pool)
        return [a for a in pool if a.follower_cost <= best + self.tie_window]

    @property
    def reached_by(self) -> tuple[int, int]:
        """(answers within the tie window of the follower's best, answers): those keeping its
        constraints, or all when none does. One of many is a best a slightly different start
        or problem may miss (docs/nash.md)."""
        return len(self._ties()), len(self._counted())

    @property
    def answer(self) -> Scored:
        """The answer that counts: among the follower's ties, the worst for the leader."""
        return max(self._ties(), key=lambda a: a.leader_cost)

    @property
    def value(self) -> float:
        """The leader's cost against the answer that counts (inf when none converged)."""
        return self.answer.leader_cost if self.answers else math.inf

    @property
    def value_optimistic(self) -> float:
        """The leader's cost with ties broken in its favour."""
        return min(a.leader_cost for a in self._ties()) if self.answers else math.inf

    def with_answers(self, more: list[Scored], failed: list[str], started_from: list[Any] | None = None) -> Entry:
        """The same commitment with more answers (e.g. from fresh starts), ``started_from``
        the other commitments' answers among their starts."""
        return Entry(self.id, self.commitment, self.origin, self.answers + tuple(more),
                     self.failed_starts + tuple(failed), self.tie_window, self.violation_tol,
                     self.started_from + tuple(started_from or ()))

    def new_starts(self, answers: list[Any]) -> list[Any]:
        """Those of ``answers`` it was not answered from yet."""
        return [a for a in answers if not any(a is b for b in self.started_from)]

    @property
    def rank(self) -> tuple[bool, float]:
        """The leader's order of commitments: those with a feasible answer first, then by value."""
        return (not self.feasible, self.value)


@dataclass(frozen=True)
class StackelbergRound:
    """What one round did (values in the game's cost units)."""

    round: int
    kind: str
    """"search" (robust commitments) or "certificate"."""
    candidates: tuple[tuple[str, float], ...]
    """Each new commitment's origin and value (inf: no answer converged; nan: not answered)."""
    best_value: float
    pool_size: int
    time_s: float
    cpu_s: float


@dataclass(frozen=True)
class Certificate:
    """The two numbers a solved Stackelberg equilibrium is certified by (module docstring)."""

    follower_regret_s: float
    leader_gain_best_s: float
    fresh_answers: tuple[tuple[str, float | None], ...]
    """Each fresh follower start and its cost (None where it failed)."""
    fresh_commitments: tuple[tuple[str, float], ...]
    """Each fresh commitment's origin and value."""
    violation: float


@dataclass(frozen=True, eq=False)
class StackelbergSolution:
    """The equilibrium found, its certificate and the pool it came from.

    Attributes:
        status: "solved" when the certificate holds, else "unverified".
        best: the chosen commitment's pool entry.
        pool: every commitment tried, in order.
        certificate: the last certificate.
        rounds: rounds run (search and certificate).
        history: each round's record.
        solve_time_s, cpu_time_s: wall and CPU time of the loop.
    """

    status: str
    best: Entry
    pool: tuple[Entry, ...]
    certificate: Certificate
    rounds: int
    history: tuple[StackelbergRound, ...]
    solve_time_s: float
    cpu_time_s: float
    options: StackelbergOptions = field(default_factory=StackelbergOptions)


class StackelbergError(SolveError):
    """No commitment of the pool got an answer from the follower."""


def _distinct(game: StackelbergGame, ranked: list[Entry], k: int) -> list[Any]:
    """The answers that count of the best entries, each strategy once, at most ``k``."""
    out: list[Any] = []
    for e in ranked:
        if not any(game.same(e.answer.answer, a) for a in out):
            out.append(e.answer.answer)
        if len(out) == k:
            break
    return out


def _values(made: list[tuple[str, Entry | None]]) -> list[tuple[str, float]]:
    """Each new commitment's origin and value (nan: it did not converge)."""
    return [(start, e.value if e is not None else math.nan) for start, e in made]


def _ranked(pool: list[Entry]) -> list[Entry]:
    """The answered entries, best first (:attr:`Entry.rank`)."""
    return sorted((e for e in pool if e.ok), key=lambda e: e.rank)


def _improves(new: Entry, old: Entry, tol: float) -> bool:
    """Whether ``new`` is a better commitment than ``old`` by more than ``tol`` (a first feasible
    answer counts as better whatever its value)."""
    return (old.rank[0] and not new.rank[0]) or (new.rank[0] == old.rank[0] and new.value < old.value - tol)


def _score(game: StackelbergGame, commitment: Any, found: list[Candidate]) -> tuple[list[Scored], list[str]]:
    scored, failed = [], []
    for cand in found:
        if not cand.success:
            failed.append(cand.start)
            continue
        leader, follower = game.costs(commitment, cand.plan)
        violation = float(game.violation(commitment, cand.plan))
        scored.append(Scored(cand.plan, cand.start, float(leader), float(follower), violation))
    return scored, failed


def solve_stackelberg(game: StackelbergGame, options: StackelbergOptions | None = None,
                      progress: Callable[[StackelbergRound], None] | None = None) -> StackelbergSolution:
    """Search and certify a Stackelberg equilibrium of ``game`` (module docstring).

    Raises:
        StackelbergError: the follower answered none of the commitments.
    """
    opts = options or StackelbergOptions()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    pool: list[Entry] = []

    def answer(cand: Candidate) -> Entry:
        # the answers that count of the best commitments are starts too: an answer a
        # certificate found from a fresh start is then tried against every later commitment
        seen = _distinct(game, _ranked(pool), opts.max_answers)
        found = game.follower_answers(cand.plan, 0) + (game.answers_from(cand.plan, seen) if seen else [])
        scored, failed = _score(game, cand.plan, found)
        entry = Entry(len(pool), cand.plan, cand.start, tuple(scored), tuple(failed), opts.tie_window,
                      opts.violation_tol, tuple(seen))
        pool.append(entry)
        return entry

    def add(cands: list[Candidate]) -> list[tuple[str, Entry | None]]:
        out: list[tuple[str, Entry | None]] = []
        for cand in cands:
            if not cand.success:
                out.append((cand.start, None))
                continue
            twin = next((e for e in pool if game.same(cand.plan, e.commitment)), None)
            # a start that lands on a commitment of the pool counts as that one
            out.append((cand.start, twin if twin is not None else answer(cand)))
        return out

    history: list[StackelbergRound] = []

    def record(kind: str, made: list[tuple[str, Entry | None]], t_wall: float, t_cpu: float) -> None:
        cands = _values(made)
        best = _ranked(pool)[0].value if any(e.ok for e in pool) else math.inf
        rec = StackelbergRound(len(history) + 1, kind, tuple(cands), best, len(pool),
                               time.perf_counter() - t_wall, time.process_time() - t_cpu)
        history.append(rec)
        if progress is not None:
            progress(rec)

    t_wall, t_cpu = time.perf_counter(), time.process_time()
    record("start", add(game.initial_commitments()), t_wall, t_cpu)
    if not any(e.ok for e in pool):
        raise StackelbergError("stackelberg: the follower's answer failed from every start to every "
                               "starting commitment", "no_answer", 0)
    fresh = 0
    certificate, certified = None, None
    for _ in range(opts.max_rounds):
        best = _ranked(pool)[0]
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        answers = _distinct(game, _ranked(pool), opts.max_answers)
        cands = game.leader_commitments(answers, best.commitment, 0)
        cands += game.refine(best.commitment, best.answer.answer)
        record("search", add(cands), t_wall, t_cpu)
        if _improves(_ranked(pool)[0], best, opts.tol):
            continue
        # no candidate improved by more than tol: certify the best with fresh starts
        fresh += 1
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        best = _ranked(pool)[0]
        certificate, found = _certify(game, pool, best, fresh, opts, add)
        record("certificate", found, t_wall, t_cpu)
        if (certificate.follower_regret_s <= opts.tol and certificate.leader_gain_best_s <= opts.tol
                and certificate.violation <= opts.violation_tol):
            certified = pool[best.id]
            break
        # a fresh start found a better answer, a fresh commitment a better value, or the answer
        # breaks the follower's constraints: the pool has what was found, so search on from
        # there and certify again with new fresh starts
    verified = certified is not None
    chosen = certified if certified is not None else _ranked(pool)[0]
    if certificate is None:
        certificate = Certificate(math.nan, math.nan, (), (), math.nan)
    return StackelbergSolution("solved" if verified else "unverified", chosen, tuple(pool), certificate,
                               len(history), tuple(history), time.perf_counter() - wall0,
                               time.process_time() - cpu0, opts)


def _certify(game: StackelbergGame, pool: list[Entry], best: Entry, fresh: int, opts: StackelbergOptions,
             add: Callable[[list[Candidate]], list[tuple[str, Entry | None]]]
             ) -> tuple[Certificate, list[tuple[str, Entry | None]]]:
    """The certificate of ``best`` (the fresh answers join its entry; fresh commitments the pool)."""
    used = best.answer
    others = _ranked([e for e in pool if e.id != best.id])
    seen = best.new_starts([a for a in _distinct(game, others, len(others)) if not game.same(a, used.answer)])
    found = game.follower_answers(best.commitment, fresh) + (game.answers_from(best.commitment, seen) if seen else [])
    scored, failed = _score(game, best.commitment, found)
    fresh_answers: list[tuple[str, float | None]] = [(s.start, s.follower_cost) for s in scored]
    fresh_answers += [(name, None) for name in failed]
    feasible = [s for s in scored if s.violation <= opts.violation_tol]
    used_ok = used.violation <= opts.violation_tol
    # the used answer is feasible: only a feasible fresh answer can beat it, and none converging
    # certifies nothing; it is not: any fresh answer is measured against it, a feasible one beats it
    against = feasible if used_ok else scored
    regret = used.follower_cost - min(s.follower_cost for s in against) if against else math.nan
    pool[best.id] = best.with_answers(scored, failed, seen)
    better = min(feasible or scored, key=lambda a: a.follower_cost, default=None)
    if better is not None and ((not used_ok and better.violation <= opts.violation_tol)
                               or used.follower_cost - better.follower_cost > opts.tol):
        # an answer the solve's starts missed: every commitment of the pool is answered from it
        # too, so no stale value stays below the truth
        for e in list(pool):
            if e.id != best.id and e.ok and e.new_starts([better.answer]):
                more, bad = _score(game, e.commitment, game.answers_from(e.commitment, [better.answer]))
                pool[e.id] = e.with_answers(more, bad, [better.answer])
    value = pool[best.id].value
    answers = _distinct(game, _ranked(pool), opts.max_answers)
    made = add(game.leader_commitments(answers, best.commitment, fresh))
    # a fresh commitment the follower answers only by breaking its constraints is no gain for
    # a leader whose own answer keeps them
    values = [pool[e.id].value for _, e in made if e is not None and pool[e.id].rank[0] <= pool[best.id].rank[0]]
    converged = sum(e is not None for _, e in made)
    # a gain over two converged commitments, or one, probes too little of the leader's plans
    gain = value - min(values, default=math.inf) if converged >= opts.min_fresh_commitments else math.nan
    # the answer this certificate tested: one it replaced is certified by the next
    violation = used.violation
    return Certificate(float(regret), float(gain), tuple(fresh_answers), tuple(_values(made)),
                       float(violation)), made

"""The opponent pool: who the learner races, how often, and how it is evaluated against them.

The pool starts with ζ and the heuristics (every registered strategy). At regular
intervals the learner races every member from both seats (:func:`evaluate`); a learner
that beats each member in more than ``admit_rate`` of those races is frozen and added.
Opponents are drawn with probability proportional to their win rate against the learner,
with a floor, so strong opponents come often and weak ones still come
(:func:`sampling_probabilities`; de Vries et al., Sec. IV "Reinforcement Learning Process").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from lapmodel.errors import InputError
from racesim.batch import run_races
from racesim.race import RaceSetup
from racesim.results import head_to_head
from strategies.base import Strategy
from strategies.registry import available, make_strategy


def sampling_probabilities(win_rates: Sequence[float], floor: float) -> np.ndarray:
    """p_i ∝ max(w_i, floor): the members' win rates against the learner, floored.

    >>> sampling_probabilities([0.6, 0.2, 0.0], floor=0.1).round(3).tolist()
    [0.667, 0.222, 0.111]

    Raises:
        InputError: an empty pool, or a floor outside (0, 1].
    """
    if not 0.0 < floor <= 1.0:
        raise InputError(f"pool.floor: must lie in (0, 1], got {floor!r}")
    w = np.asarray(win_rates, dtype=np.float64)
    if w.size == 0:
        raise InputError("pool: no opponents")
    w = np.maximum(np.nan_to_num(w, nan=1.0), floor)
    return w / w.sum()


@dataclass(frozen=True)
class Member:
    """One opponent: a name and how to make a fresh strategy of it.

    Attributes:
        name: ``"zeta"``, a heuristic, or ``"pool-3"`` for a frozen learner.
        spec: what make_strategy builds (``"ppo:<path>?sample"`` for a frozen learner).
    """

    name: str
    spec: str

    def make(self) -> Strategy:
        """A fresh strategy of this member."""
        return make_strategy(self.spec)


class OpponentPool:
    """The members and their latest win rates against the learner.

    Args:
        members: the starting members.
        floor: smallest sampling weight of a member.

    A member never evaluated has win rate 1 (assume it strong until shown otherwise).
    """

    def __init__(self, members: Sequence[Member], floor: float = 0.1) -> None:
        if not members:
            raise InputError("pool: no opponents")
        self.members = list(members)
        self.floor = float(floor)
        self.win_rates = {m.name: 1.0 for m in self.members}
        sampling_probabilities([1.0], self.floor)  # checks the floor now

    @classmethod
    def initial(cls, floor: float = 0.1, names: Sequence[str] | None = None) -> OpponentPool:
        """ζ and the heuristics: every registered strategy unless ``names`` are given."""
        chosen = list(names) if names is not None else [n for n in available()]
        return cls([Member(n, n) for n in chosen], floor)

    def add(self, member: Member) -> None:
        """Admit a frozen learner; it starts as strong as it was when frozen (rate 1)."""
        self.members.append(member)
        self.win_rates[member.name] = 1.0

    def probabilities(self) -> np.ndarray:
        """Sampling probability of each member, in order."""
        return sampling_probabilities([self.win_rates[m.name] for m in self.members], self.floor)

    def sample(self, rng: np.random.Generator) -> tuple[str, Strategy]:
        """Draw an opponent for an episode: (name, fresh strategy)."""
        m = self.members[int(rng.choice(len(self.members), p=self.probabilities()))]
        return m.name, m.make()


@dataclass(frozen=True)
class Matchup:
    """The learner against one member over the evaluation races.

    Attributes:
        opponent: the member's name.
        races: races played (both seats).
        learner_wins: races the learner won.
        opponent_wins: races the member won (the rest: neither finished).
        learner_wins_by_seat: (started first, started second).
        mean_gap_s: the learner's mean finishing gap T_opp - T_learner over finished races.
    """

    opponent: str
    races: int
    learner_wins: int
    opponent_wins: int
    learner_wins_by_seat: tuple[int, int]
    mean_gap_s: float

    @property
    def learner_rate(self) -> float:
        """Share of the races the learner won."""
        return self.learner_wins / self.races if self.races else 0.0

    @property
    def opponent_rate(self) -> float:
        """Share of the races the member won (its sampling weight)."""
        return self.opponent_wins / self.races if self.races else 0.0


Duel = tuple[Member, int, int]
"""One evaluation race: (the member, the learner's seat 0 or 1, the race seed)."""


def evaluation_duels(member: Member, seeds: Sequence[int]) -> list[Duel]:
    """The learner against ``member`` on every seed from both seats, first seat first."""
    return [(member, seat, int(seed)) for seat in (0, 1) for seed in seeds]


def race_duels(setup: RaceSetup, learner: Callable[[], Strategy], duels: Sequence[Duel]
               ) -> list[tuple[int, float]]:
    """(the learner's score 1/0/-1, its finishing gap or NaN) of each duel, in order.

    The races run side by side (:func:`racesim.batch.run_races`), so a policy's decisions
    are asked for in batches; each race is the one it would be alone, so any split of the
    duels into calls gives the same outcomes."""
    jobs = [(setup, [member.make(), learner()] if seat == 1 else [learner(), member.make()], seed)
            for member, seat, seed in duels]
    outcomes = []
    for (_, seat, _), log in zip(duels, run_races(jobs, lap_rows=False), strict=True):
        duel = head_to_head(log.results, seat, 1 - seat)
        outcomes.append((int(duel.score), float(duel.gap_s) if duel.decided else float("nan")))
    return outcomes


def matchup(member: Member, duels: Sequence[Duel], outcomes: Sequence[tuple[int, float]]) -> Matchup:
    """The record of :func:`evaluation_duels` against ``member`` from their outcomes."""
    wins, losses, by_seat, gaps = 0, 0, [0, 0], []
    for (_, seat, _), (result, gap) in zip(duels, outcomes, strict=True):
        wins += result == 1
        losses += result == -1
        by_seat[seat] += result == 1
        if np.isfinite(gap):
            gaps.append(gap)
    mean_gap = float(np.mean(gaps)) if gaps else float("nan")
    return Matchup(member.name, len(duels), wins, losses, (by_seat[0], by_seat[1]), mean_gap)


def evaluate(setup: RaceSetup, learner: Callable[[], Strategy], member: Member,
             seeds: Sequence[int]) -> Matchup:
    """The learner against ``member`` on every seed from both seats (:func:`race_duels`)."""
    duels = evaluation_duels(member, seeds)
    return matchup(member, duels, race_duels(setup, learner, duels))

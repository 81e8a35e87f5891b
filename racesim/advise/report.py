"""What ``racesim advise`` answers: the odds of each candidate, the recommendation, how sure.

Frozen records built by racesim.advise.rollouts, and their JSON form (the ``--json`` object; the
keys are documented in docs/advise.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from lapmodel.files import jsonable
from racesim.fixed_plans import LapChoice

TIE_GAP_S = 0.05
"""Two candidates with the same wins on every seed whose margins differ by less than this
(seconds, a twentieth of a second over a race) are a tie."""


@dataclass(frozen=True)
class Odds:
    """One candidate against one rival.

    Attributes:
        rival: the rival's name.
        win_prob: share of rollouts in which the car was classified ahead of it.
        ci95: Wilson 95 % interval of that share.
        expected_gap_s: mean of the rival's race time minus the car's (> 0: ahead) over the
            rollouts both finished; nan if none.
    """

    rival: str
    win_prob: float
    ci95: tuple[float, float]
    expected_gap_s: float


@dataclass(frozen=True)
class CandidateOdds:
    """One candidate decision and how the rest of the race went after it.

    Attributes:
        choice: the decision for this lap.
        label: its short name.
        tags: ``"zeta"`` and/or ``"policy"`` when it is what they would do.
        win_prob: share of rollouts finishing ahead of every rival (with two cars: winning).
        ci95: Wilson 95 % interval of ``win_prob``.
        expected_gap_s: mean margin over the nearest rival (the smallest rival-minus-car
            race time), where all finished.
        retired: share of rollouts in which the car did not finish.
        vs: the odds against each rival.
    """

    choice: LapChoice
    label: str
    tags: tuple[str, ...]
    win_prob: float
    ci95: tuple[float, float]
    expected_gap_s: float
    retired: float
    vs: tuple[Odds, ...]


@dataclass(frozen=True)
class Paired:
    """Candidate ``a`` against candidate ``b`` on the shared seeds.

    Attributes:
        a: index of the first candidate.
        b: index of the second (None when there is none: then the figures are nan).
        win_prob_diff: a's win probability minus b's, on the same seeds.
        diff_ci95: normal 95 % interval of that paired difference.
        p_better: probability that a's true win probability exceeds b's (normal
            approximation of the paired difference; 0.5 when they never differ).
        intervals_overlap: whether their Wilson intervals overlap.
        gap_diff_s: mean paired difference of their margins over the nearest rival, seconds.
    """

    a: int
    b: int | None
    win_prob_diff: float
    diff_ci95: tuple[float, float]
    p_better: float
    intervals_overlap: bool
    gap_diff_s: float

    @property
    def verdict(self) -> str:
        """How ``a`` compares with ``b``, in the words of the pit wall.

        ``"tie"``: the same wins on every seed and margins within TIE_GAP_S; ``"same odds"``:
        the same wins on every seed, a margin that differs; ``"too close to call"``: the paired
        interval of the difference holds 0; ``"better"`` or ``"worse"``; ``"none"`` without
        a ``b``.

        >>> Paired(0, 1, 0.0, (0.0, 0.0), 0.5, True, -0.001).verdict
        'tie'
        >>> Paired(0, 1, 0.0, (0.0, 0.0), 0.5, True, 2.0).verdict
        'same odds'
        >>> Paired(0, 1, 0.04, (-0.01, 0.09), 0.9, True, 2.0).verdict
        'too close to call'
        """
        if self.b is None:
            return "none"
        if self.win_prob_diff == 0.0 and self.diff_ci95 == (0.0, 0.0):
            return "tie" if abs(self.gap_diff_s) < TIE_GAP_S else "same odds"
        if self.diff_ci95[0] <= 0.0 <= self.diff_ci95[1]:
            return "too close to call"
        return "better" if self.win_prob_diff > 0 else "worse"

    def to_json(self) -> dict[str, Any]:
        """The comparison as JSON."""
        return {"win_prob_diff": self.win_prob_diff, "diff_ci95": list(self.diff_ci95),
                "p_better": self.p_better, "intervals_overlap": self.intervals_overlap,
                "gap_diff_s": self.gap_diff_s, "verdict": self.verdict}


@dataclass(frozen=True)
class Advice:
    """The pit wall's answer for one car at one lap start."""

    car: str
    lap: int
    """The lap that starts now (1-based)."""
    laps_remaining: int
    soc: float
    following: bool
    """Whether the car is within the interaction horizon of the car ahead (gap targets)."""
    candidates: tuple[CandidateOdds, ...]
    recommended: int
    confidence: Paired
    """The recommended candidate against the runner-up: how sure the recommendation is."""
    zeta: int
    """Index of ζ's decision among the candidates."""
    recommended_vs_zeta: Paired
    policy: int | None
    """Index of the policy's decision, or None (see ``policy_reason``)."""
    policy_vs_zeta: Paired | None
    policy_spec: str | None
    policy_reason: str
    rollouts: int
    workers: int
    seeds_from: int
    """The first rollout seed (all are drawn from the scenario's seed or ``--seed``)."""
    noise: str
    wall_time_s: float
    loss_reasons: tuple[str, ...] = ()
    """Per candidate: why it loses every rollout (racesim/advise/losses.py), or ``""``."""

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` object (NaN written as null)."""
        rec = self.candidates[self.recommended]
        c = self.confidence
        policy: dict[str, Any] | None = None
        if self.policy is not None and self.policy_vs_zeta is not None:
            policy = {"spec": self.policy_spec, **_brief(self.candidates[self.policy], self.policy),
                      "policy_vs_zeta": self.policy_vs_zeta.to_json()}
        return jsonable({
            "car": self.car, "lap": self.lap, "laps_remaining": self.laps_remaining, "soc": self.soc,
            "following": self.following,
            "recommended": {**_brief(rec, self.recommended), "runner_up": c.b,
                            "vs_runner_up": c.to_json()},
            "candidates": [{**_candidate(o), "why_it_loses": self._loss_reason(i) or None}
                           for i, o in enumerate(self.candidates)],
            "zeta": {**_brief(self.candidates[self.zeta], self.zeta),
                     "recommended_vs_zeta": self.recommended_vs_zeta.to_json()},
            "policy": policy,
            "policy_reason": self.policy_reason or None,
            "rollouts": self.rollouts, "workers": self.workers, "seeds_from": self.seeds_from,
            "noise": self.noise, "wall_time_s": self.wall_time_s,
        })

    def _loss_reason(self, i: int) -> str:
        return self.loss_reasons[i] if i < len(self.loss_reasons) else ""


def decision_json(choice: LapChoice) -> dict[str, Any]:
    """A decision as JSON: what to drive, whether to stop, what to charge."""
    return {"energy": choice.energy, "gap_target": choice.gap_target, "pit": choice.pit,
            "charge": choice.charge if choice.pit else 0.0}


def _brief(o: CandidateOdds, index: int) -> dict[str, Any]:
    return {"index": index, "label": o.label, "decision": decision_json(o.choice),
            "win_prob": o.win_prob, "ci95": list(o.ci95), "expected_gap_s": o.expected_gap_s}


def _candidate(o: CandidateOdds) -> dict[str, Any]:
    return {"label": o.label, "tags": list(o.tags), "decision": decision_json(o.choice),
            "win_prob": o.win_prob, "ci95": list(o.ci95), "expected_gap_s": o.expected_gap_s,
            "retired": o.retired,
            "vs": {v.rival: {"win_prob": v.win_prob, "ci95": list(v.ci95),
                             "expected_gap_s": v.expected_gap_s} for v in o.vs}}


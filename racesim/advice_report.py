"""What ``racesim advise`` answers: the odds of each candidate, the recommendation, how sure.

Frozen records built by racesim.advise, and their JSON form (the ``--json`` object; the
keys are documented in docs/advise.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from racesim.fixed_plans import LapChoice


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
class Confidence:
    """How sure the recommendation is: the paired comparison with the runner-up.

    Attributes:
        runner_up: index of the second-best candidate (None with one candidate).
        win_prob_diff: best minus runner-up win probability on the shared seeds.
        diff_ci95: normal 95 % interval of that paired difference.
        p_better: probability that the best's true win probability exceeds the runner-up's
            (normal approximation of the paired difference).
        intervals_overlap: whether their Wilson intervals overlap.
        gap_diff_s: mean paired difference of their margins, seconds.
    """

    runner_up: int | None
    win_prob_diff: float
    diff_ci95: tuple[float, float]
    p_better: float
    intervals_overlap: bool
    gap_diff_s: float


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
    confidence: Confidence
    zeta: int
    """Index of ζ's decision among the candidates."""
    policy: int | None
    """Index of the policy's decision, or None (see ``policy_reason``)."""
    policy_spec: str | None
    policy_reason: str
    rollouts: int
    workers: int
    seeds_from: int
    """The first rollout seed (all are drawn from the scenario's seed or ``--seed``)."""
    noise: str
    wall_time_s: float

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` object (NaN written as null)."""
        rec = self.candidates[self.recommended]
        c = self.confidence
        policy: dict[str, Any] | None = None
        if self.policy is not None:
            policy = {"spec": self.policy_spec, **_brief(self.candidates[self.policy], self.policy)}
        return _clean({
            "car": self.car, "lap": self.lap, "laps_remaining": self.laps_remaining, "soc": self.soc,
            "following": self.following,
            "recommended": {**_brief(rec, self.recommended),
                            "runner_up": c.runner_up, "win_prob_diff": c.win_prob_diff,
                            "diff_ci95": list(c.diff_ci95), "p_better_than_runner_up": c.p_better,
                            "intervals_overlap": c.intervals_overlap, "gap_diff_s": c.gap_diff_s},
            "candidates": [_candidate(o) for o in self.candidates],
            "zeta": _brief(self.candidates[self.zeta], self.zeta),
            "policy": policy,
            "policy_reason": self.policy_reason or None,
            "rollouts": self.rollouts, "workers": self.workers, "seeds_from": self.seeds_from,
            "noise": self.noise, "wall_time_s": self.wall_time_s,
        })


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


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    return x

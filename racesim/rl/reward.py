"""The reward of a race, from the ego car's point of view (DESIGN.md, de Vries et al. Sec. IV).

The finishing gap ``gap = T_rival - T_ego`` is positive when the ego car won.

* Sparse, at the finish: ``w_win * sign(gap) + w_gap * gap``.
* Shaping, at every decision: ``γ Φ(s') - Φ(s)`` with ``Φ = w_pred * sign(x) * log(1 + |x|)``
  of the predicted finishing gap ``x`` (from ζ's remaining-time estimates), and
  ``Φ(terminal) = 0``: the last step gets ``r_sparse - Φ(s_{N-1})``.

With ``Φ(terminal) = 0`` the shaping telescopes: for any policy the discounted shaped return
is the discounted sparse return minus ``Φ(s_0)``, a constant, so the optimal policy is the
same (Ng et al., 1999). The paper's text gives the last step ``r_sparse`` alone, which drops
``-Φ(s_{N-1})`` and breaks that guarantee; docs/rl.md says so.

>>> cfg = RewardConfig(w_win=1.0, w_gap=0.01, w_pred=0.1, gamma=0.99)
>>> round(sparse(cfg, 10.0), 3), round(potential(cfg, 0.0), 3)
(1.1, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated

from lapmodel.config import Checked, non_negative, open_fraction, positive


@dataclass(frozen=True)
class RewardConfig(Checked):
    """Weights of the reward (values and reasons in scenarios/train.toml).

    Attributes:
        w_win: reward of winning (its negative for losing).
        w_gap: reward per second of finishing gap.
        w_pred: scale of the potential of the predicted finishing gap.
        gamma: the discount factor PPO uses (shaping must use the same).
        gap_clip_s: finishing and predicted gaps are clipped to ± this, seconds; also the
            gap a retirement counts as (the car that finished wins by it).
    """

    w_win: Annotated[float, non_negative] = 1.0
    w_gap: Annotated[float, non_negative] = 0.002
    w_pred: Annotated[float, non_negative] = 0.1
    gamma: Annotated[float, open_fraction] = 0.995
    gap_clip_s: Annotated[float, positive] = 600.0


def _clip(cfg: RewardConfig, x: float) -> float:
    return max(-cfg.gap_clip_s, min(cfg.gap_clip_s, x))


def sparse(cfg: RewardConfig, gap: float) -> float:
    """``w_win * sign(gap) + w_gap * gap`` of the finishing gap (clipped), seconds."""
    g = _clip(cfg, gap)
    sign = (g > 0) - (g < 0)
    return cfg.w_win * sign + cfg.w_gap * g


def potential(cfg: RewardConfig, predicted_gap: float) -> float:
    """Φ = w_pred * sign(x) * log(1 + |x|) of the predicted finishing gap x (clipped)."""
    x = _clip(cfg, predicted_gap)
    return cfg.w_pred * math.copysign(math.log1p(abs(x)), x)


def shaping(cfg: RewardConfig, phi: float, phi_next: float) -> float:
    """γ Φ(s') - Φ(s); pass ``phi_next = 0`` for the terminal state."""
    return cfg.gamma * phi_next - phi


def finishing_gap(cfg: RewardConfig, ego_time: float | None, rival_time: float | None) -> float:
    """``T_rival - T_ego``; a car that did not finish loses by ``gap_clip_s`` (0 if neither did)."""
    if ego_time is None and rival_time is None:
        return 0.0
    if ego_time is None:
        return -cfg.gap_clip_s
    if rival_time is None:
        return cfg.gap_clip_s
    return rival_time - ego_time

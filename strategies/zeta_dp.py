"""The Bellman steps of ζ (strategies/zeta.py), vectorised over the SoC grid.

Each works on one lap count ``n`` at a time; values are arrays over the grid points ``i``
(SoC ``i*h``). With W the stay-out value and P the pit-now value (module docstring of
:mod:`strategies.zeta`):

    W_i = min_e [ T(e) + V_{i-k(e)} ]                          (stay_out)
    P_i = L_pit + overhead + min_{j > i} [ F_j + W_j ] - F_i     (pit_now)

where ``F`` is the charge time from empty, and the pit threshold is the cut ``c`` such
that the rule "pit iff i < c" loses least against the pointwise choice min(P, W)
(best_cut, threshold_soc).
"""

from __future__ import annotations

import math

import numpy as np

_TIE_S = 1e-9  # a pit stop must win by more than this to be taken (ties stay out)
# A car whose SoC sits on the cut but, after summing budgets, 1e-15 below it must stay out
# as the DP assumed; a state within this of the cut is the cut.
_THRESHOLD_GUARD = 1e-9
_BIG = 1e300  # stands in for an infinite loss, so that maxima stay comparable


def stay_out(v_prev: np.ndarray, k_budgets: np.ndarray,
             lap_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W_i = min_e [T(e) + V_{i-k(e)}]: drive one lap without stopping.

    Args:
        v_prev: value with one lap fewer at each grid point (inf where a lap may not end).
        k_budgets: the budgets in grid steps, increasing.
        lap_times: the free-air lap time of each budget, seconds.

    Returns:
        W at each grid point (inf where no budget is feasible) and the index into
        ``k_budgets`` of the best budget (the smallest among equals).
    """
    size = v_prev.size
    w = np.full(size, np.inf)
    best = np.zeros(size, dtype=np.int64)
    # One vector operation per budget (about a hundred), not per grid point.
    for idx, (k, t) in enumerate(zip(k_budgets.tolist(), lap_times.tolist(), strict=True)):
        cand = np.full(size, np.inf)
        cand[k:] = t + v_prev[: size - k]
        better = cand < w
        w = np.where(better, cand, w)
        best[better] = idx
    return w, best


def pit_now(w: np.ndarray, f_charge: np.ndarray, fixed_s: float) -> tuple[np.ndarray, np.ndarray]:
    """P_i = fixed + min_{j > i} [F_j + W_j] - F_i: stop now, charge to j, drive the lap.

    Args:
        w: the stay-out value at each grid point (after charging, the lap is driven).
        f_charge: charge time from empty to each grid point, without the overhead, s.
        fixed_s: pit-lane loss plus the charger's per-stop overhead, s.

    Returns:
        P at each grid point (inf at full, where nothing can be charged) and the grid
        index charged to (-1 where P is inf; the least charge among equals).
    """
    g = f_charge + w
    size = g.size
    # suffix minimum over j >= i, then shifted by one so that j > i (a stop charges something)
    suffix = np.minimum.accumulate(g[::-1])[::-1]
    p = np.full(size, np.inf)
    p[:-1] = fixed_s + suffix[1:] - f_charge[:-1]
    # The first j >= i at which g equals the suffix minimum is the first "record" from the
    # right at or after i (a record: g_j <= min over k > j).
    is_record = np.append(g[:-1] <= suffix[1:], True)
    records = np.flatnonzero(is_record)
    first = records[np.searchsorted(records, np.arange(size))]
    j_best = np.full(size, -1, dtype=np.int64)
    j_best[:-1] = first[1:]
    j_best[~np.isfinite(p)] = -1
    return p, j_best


def best_cut(p: np.ndarray, w: np.ndarray) -> tuple[int, float]:
    """The grid index c minimising the worst loss of "pit iff i < c" against min(P, W).

    Args:
        p: pit-now value at each grid point.
        w: stay-out value at each grid point.

    Returns:
        c, and the worst one-lap loss of that rule (0 when pitting is optimal exactly
        below c, i.e. the pointwise choice is a threshold).
    """
    with np.errstate(invalid="ignore"):  # inf - inf where neither is feasible: no loss
        pit_better = p < w - _TIE_S
        gain_pit = np.where(pit_better, np.nan_to_num(w - p, nan=0.0, posinf=_BIG), 0.0)
        gain_out = np.where(pit_better, 0.0, np.nan_to_num(p - w, nan=0.0, posinf=_BIG))
    size = p.size
    # loss(c) = max( max_{i<c} gain_out_i , max_{i>=c} gain_pit_i ), for c = 0..size
    prefix = np.concatenate(([0.0], np.maximum.accumulate(gain_out)))
    suffix = np.concatenate((np.maximum.accumulate(gain_pit[::-1])[::-1], [0.0]))
    loss = np.maximum(prefix, suffix)
    c = int(np.argmin(loss))  # first minimiser: the lowest threshold among equals
    return min(c, size - 1), float(loss[c])


def threshold_soc(cut: int, p: np.ndarray, w: np.ndarray, h: float) -> float:
    """The SoC of the cut, refined to where the lines W and P cross between grid points.

    Args:
        cut: the grid index from :func:`best_cut`.
        p: pit-now value at each grid point.
        w: stay-out value at each grid point.
        h: the grid step.

    Returns:
        θ: pit at a lap start with SoC below it (less a 1e-9 guard against round-off).
    """
    if cut == 0:
        return 0.0
    d0, d1 = w[cut - 1] - p[cut - 1], w[cut] - p[cut]  # > 0 pit better, <= 0 stay out
    frac = 1.0
    if math.isfinite(d0) and math.isfinite(d1) and d0 > d1:
        frac = min(1.0, max(0.0, d0 / (d0 - d1)))
    return max(0.0, (cut - 1 + frac) * h - _THRESHOLD_GUARD)

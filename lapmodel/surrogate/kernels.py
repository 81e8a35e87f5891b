"""The surrogate lap model's compiled kernels: a pair's lap and the inversion.

:class:`lapmodel.transition.SurrogateLapModel` asks :func:`pair_lap` for every lap of two
cars close together and :func:`invert` for the follower's budget of a gap-change target (at
about a third of a shipped race's car-laps). In numpy each network row costs a handful of
calls of about a microsecond each; compiled with numba, each is one call: the frontier's
table look-ups, the network row by row (one for a lap, about six for the inversion) and the
bracket's bookkeeping. ``_lap_time`` and ``_energy_for_time`` are the compiled twins of
:class:`lapmodel.transition.FreeAirLapModel`'s table look-ups, the same arithmetic.

The kernels evaluate the same folded networks as :class:`lapmodel.surrogate.model.Surrogate`
(input and output scalers inside the first and last layers), row by row, so a row's result
never depends on what else is evaluated. A surrogate in two parts adds its order classifier:
its logit picks the regressor's branch at every row, and the inversion finds where it changes
sign before it looks for the target on either side (:func:`invert`). One in one part passes an
empty classifier (no layers). Their sums run in another order than numpy's matrix
products and their tanh goes through one exp: the residuals differ from numpy's by rounding
(about 1e-15), far below the root-find's tolerance. The race's laps and the inversion use
this one network row, so the inversion's root is of the prediction the race uses.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

BOUNDARY_COARSE = 1e-3
"""The classifier's boundary is first found to this share of the follower's budget range; only
a target between the two branches' changes at its ends has it found to the tolerance."""
_CACHE = True
"""numba keeps the compiled kernels beside this file (``__pycache__``), so a process
compiles them once per installation, not at every start."""


@njit(cache=_CACHE)
def _lap_time(e: float, table: np.ndarray, times: np.ndarray) -> float:
    """The free-air lap time of budget ``e`` (``FreeAirLapModel._lap_time``)."""
    e_min, inv_step, e_top, t_fastest = table[0], table[1], table[2], table[3]
    if e >= e_top:
        return t_fastest
    x = (e - e_min) * inv_step
    i = int(x)
    w = x - i
    if w > 0.0:
        return times[i] + (times[i + 1] - times[i]) * w
    return times[i]


@njit(cache=_CACHE)
def _energy_for_time(lap_time: float, table: np.ndarray, times: np.ndarray, neg_times: np.ndarray,
                     energies: np.ndarray) -> float:
    """The budget of the free-air lap of ``lap_time`` s (``FreeAirLapModel.energy_for_time``)."""
    e_min, e_top, t_fastest, t_slowest, step = table[0], table[2], table[3], table[4], table[5]
    if lap_time <= t_fastest:
        return e_top
    if lap_time >= t_slowest:
        return e_min
    j = np.searchsorted(neg_times, -lap_time)  # first grid point at least as fast
    t_hi, t_lo = times[j - 1], times[j]
    return energies[j - 1] + (t_hi - lap_time) / (t_hi - t_lo) * step


@njit(cache=_CACHE)
def _tanh(x: float) -> float:
    """tanh through one exp (``math.tanh`` costs twice as much and is most of a row's time);
    its absolute error is a few 1e-16, as numpy's."""
    if x > 20.0:
        return 1.0
    if x < -20.0:
        return -1.0
    u = math.exp(2.0 * x)
    return (u - 1.0) / (u + 1.0)


@njit(cache=_CACHE, fastmath={"reassoc"})
def _forward(g: float, e_l: float, e_f: float, flat: np.ndarray, shapes: np.ndarray, h: np.ndarray,
             nxt: np.ndarray, first: int, n_last: int) -> None:
    """The network's outputs ``first`` to ``first + n_last - 1`` (residuals, s and battery
    fraction, or the classifier's logit) at one row, into ``nxt[:n_last]``.

    ``flat`` holds the folded layers one after the other, each (outputs, inputs + 1) in
    row-major order (an output's weights together, its bias last); ``shapes`` their (inputs,
    outputs); ``h`` is scratch. Each output's sum may be reassociated (so it vectorises): the
    order is fixed by the compiled code, the same for every row and every call."""
    h[0], h[1], h[2] = g, e_l, e_f
    off = 0
    n_layers = shapes.shape[0]
    for k in range(n_layers):
        n_in, n_out = shapes[k, 0], shapes[k, 1]
        last = k == n_layers - 1
        j0 = first if last else 0
        n_used = n_last if last else n_out
        for j in range(n_used):
            row = off + (j0 + j) * (n_in + 1)
            acc = 0.0
            for i in range(n_in):
                acc += h[i] * flat[row + i]
            nxt[j] = acc + flat[row + n_in]
        if not last:
            for j in range(n_out):
                h[j] = _tanh(nxt[j])
        off += (n_in + 1) * n_out


@njit(cache=_CACHE)
def _branch(g: float, e_l: float, e_f: float, clf: np.ndarray, clf_shapes: np.ndarray, h: np.ndarray,
            nxt: np.ndarray) -> int:
    """The regressor's first output of the order the classifier predicts at this row: 4 where
    the follower passes (logit > 0), else 0; always 0 without a classifier."""
    if clf_shapes.shape[0] == 0:
        return 0
    _forward(g, e_l, e_f, clf, clf_shapes, h, nxt, 0, 1)
    return 4 if nxt[0] > 0.0 else 0


@njit(cache=_CACHE)
def _branch_outputs(g: float, e_l: float, e_f: float, flat: np.ndarray, shapes: np.ndarray, h: np.ndarray,
                    nxt: np.ndarray, first: int) -> int:
    """The residuals of the regressor's branch from output ``first`` at one row, into ``nxt``
    from the index it returns: the staying branch (``first`` 0) at 0; the passing one (4) at 4,
    after both branches' outputs, held to the staying one's gap change
    (:func:`lapmodel.surrogate.model.hold_pass`)."""
    if first == 0:
        _forward(g, e_l, e_f, flat, shapes, h, nxt, 0, 4)
        return 0
    _forward(g, e_l, e_f, flat, shapes, h, nxt, 0, 8)
    excess = (nxt[5] - nxt[4]) - (nxt[1] - nxt[0])
    if excess > 0.0:
        nxt[5] -= excess
    return 4


@njit(cache=_CACHE)
def _band_budget(e: float, t_ref: float, table: np.ndarray, times: np.ndarray, neg_times: np.ndarray,
                 energies: np.ndarray) -> float:
    """Follower budget ``e`` moved inside the design's band of free-air time differences
    around the leader's ``t_ref`` (the networks' input)."""
    t = _lap_time(e, table, times)
    lo_t, hi_t = t_ref + table[6], t_ref + table[7]
    if lo_t <= t <= hi_t:
        return e
    return _energy_for_time(lo_t if t < lo_t else hi_t, table, times, neg_times, energies)


@njit(cache=_CACHE)
def _change_at(e: float, g: float, e_l: float, t_lead: float, t_ref: float, table: np.ndarray,
               times: np.ndarray, neg_times: np.ndarray, energies: np.ndarray, flat: np.ndarray,
               shapes: np.ndarray, h: np.ndarray, nxt: np.ndarray, first: int) -> float:
    """The predicted gap change of follower budget ``e`` on the regressor's branch from output
    ``first``: its own free-air lap plus the residuals at the budget moved inside the band."""
    e_in = _band_budget(e, t_ref, table, times, neg_times, energies)
    k = _branch_outputs(g, e_l, e_in, flat, shapes, h, nxt, first)
    return _lap_time(e, table, times) - t_lead + nxt[k + 1] - nxt[k]


@njit(cache=_CACHE)
def _logit_at(e: float, g: float, e_l: float, t_ref: float, table: np.ndarray, times: np.ndarray,
              neg_times: np.ndarray, energies: np.ndarray, clf: np.ndarray, clf_shapes: np.ndarray,
              h: np.ndarray, nxt: np.ndarray) -> float:
    """The classifier's logit at follower budget ``e`` (moved inside the band as for the residuals)."""
    _forward(g, e_l, _band_budget(e, t_ref, table, times, neg_times, energies), clf, clf_shapes, h, nxt, 0, 1)
    return nxt[0]


@njit(cache=_CACHE)
def residual_row(g: float, e_l: float, e_f: float, flat: np.ndarray, shapes: np.ndarray, clf: np.ndarray,
                 clf_shapes: np.ndarray, scratch: np.ndarray, out: np.ndarray) -> None:
    """The four residuals at one row (inputs inside the domain), of the order the classifier
    predicts in two parts, into ``out``: :meth:`lapmodel.surrogate.model.Surrogate.residual_one`."""
    h, nxt = scratch[0], scratch[1]
    k = _branch_outputs(g, e_l, e_f, flat, shapes, h, nxt, _branch(g, e_l, e_f, clf, clf_shapes, h, nxt))
    out[0], out[1], out[2], out[3] = nxt[k], nxt[k + 1], nxt[k + 2], nxt[k + 3]


@njit(cache=_CACHE)
def pair_lap(gap: float, leader_energy: float, follower_energy: float, table: np.ndarray, times: np.ndarray,
             neg_times: np.ndarray, energies: np.ndarray, flat: np.ndarray, shapes: np.ndarray,
             clf: np.ndarray, clf_shapes: np.ndarray,
             scratch: np.ndarray) -> tuple[float, float, float, float, bool]:
    """A pair's lap at a gap inside the domain's largest: (leader's and follower's lap time,
    their energies used, clamped), as ``lapmodel.transition.SurrogateLapModel.lap`` states it.

    The free-air laps of the budgets as given, plus the residuals at the inputs clamped into
    the domain, with the follower's budget moved onto the design's band of free-air time
    differences where it lies outside; in two parts, on the branch of the order the classifier
    predicts there."""
    e_min, t_fastest, t_slowest, flat_out = table[0], table[3], table[4], table[16]
    g = table[8] if gap < table[8] else gap
    e_l = min(max(leader_energy, table[10]), table[11])
    e_f = min(max(follower_energy, table[12]), table[13])
    e = leader_energy if leader_energy > e_min else e_min
    t_l, u_l = _lap_time(e, table, times), min(e, flat_out)
    e = follower_energy if follower_energy > e_min else e_min
    t_f, u_f = _lap_time(e, table, times), min(e, flat_out)
    clamped = g != gap or e_l != leader_energy or e_f != follower_energy
    if clamped:
        dt = _lap_time(max(e_f, e_min), table, times) - _lap_time(max(e_l, e_min), table, times)
    else:
        dt = t_f - t_l
    if not table[6] <= dt <= table[7]:  # outside the design's band: onto its edge
        target = _lap_time(max(e_l, e_min), table, times) + (table[6] if dt < table[6] else table[7])
        if target <= t_fastest:
            e_f = flat_out
        elif target >= t_slowest:
            e_f = e_min
        else:
            e_f = _energy_for_time(target, table, times, neg_times, energies)
        clamped = True
    h, nxt = scratch[0], scratch[1]
    k = _branch_outputs(g, e_l, e_f, flat, shapes, h, nxt, _branch(g, e_l, e_f, clf, clf_shapes, h, nxt))
    # a lap never uses more than its budget (the game's energy constraint)
    return (t_l + nxt[k], t_f + nxt[k + 1], min(max(u_l + nxt[k + 2], 0.0), leader_energy),
            min(max(u_f + nxt[k + 3], 0.0), follower_energy), clamped)


@njit(cache=_CACHE)
def invert(gap: float, leader_energy: float, gap_change: float, table: np.ndarray, shifts: np.ndarray,
           times: np.ndarray, neg_times: np.ndarray, energies: np.ndarray, flat: np.ndarray,
           shapes: np.ndarray, clf: np.ndarray, clf_shapes: np.ndarray, scratch: np.ndarray) -> tuple[float, int]:
    """The follower's budget whose predicted change is ``gap_change``, and a flag: 0 found,
    1 clamped (the target lies beyond what the budgets reach, or in the jump without needing a
    pass), 2 at an end of the domain exactly.

    ``table`` holds the scalars (:func:`constants`), ``times``, ``neg_times`` and ``energies``
    the free-air frontier's table, ``flat`` and ``shapes`` the regressor and ``clf`` and
    ``clf_shapes`` the classifier (:func:`pack_layers`; no layers for a surrogate in one part),
    ``scratch`` three rows of work space (:func:`scratch_for`, with room for the bracket's first
    points). The gap and the leader's budget are clamped into the domain for the residuals.

    In one part, the root of the smooth prediction (:func:`_root_on`) over the domain. In two
    parts the prediction jumps down where the classifier's logit turns positive (more budget,
    the follower passes). Where the logit changes sign across the domain, the budget where it
    does is bracketed (Illinois steps on the logit) by ``a``, the largest budget found that keeps
    the order, and ``b``, the smallest that passes: first to :data:`BOUNDARY_COARSE` of the budget
    range, then, only for a target between the branches' changes at those two, to the
    tolerance. A target the staying branch reaches at ``a`` is sought on it below ``a``, one the
    passing branch reaches at ``b`` on it above ``b``. A target in between lies in the jump: one that
    needs a pass (the gap plus the target below zero) gets ``b``, the least budget that passes;
    one that keeps the order gets ``a``, flagged, the closest the follower comes without passing.
    """
    g = min(max(gap, table[8]), table[9])
    e_l = min(max(leader_energy, table[10]), table[11])
    lo, hi, tol = table[12], table[13], table[14]
    t_lead = _lap_time(max(leader_energy, table[0]), table, times)
    t_ref = _lap_time(max(e_l, table[0]), table, times)
    h, nxt, pts = scratch[0], scratch[1], scratch[2]
    if clf_shapes.shape[0] == 0:
        return _root_on(lo, hi, 0, g, e_l, gap_change, t_lead, t_ref, table, shifts, times, neg_times,
                        energies, flat, shapes, h, nxt, pts)
    la = _logit_at(lo, g, e_l, t_ref, table, times, neg_times, energies, clf, clf_shapes, h, nxt)
    lb = _logit_at(hi, g, e_l, t_ref, table, times, neg_times, energies, clf, clf_shapes, h, nxt)
    if la > 0.0 or lb <= 0.0:  # one order across the domain
        return _root_on(lo, hi, 4 if la > 0.0 else 0, g, e_l, gap_change, t_lead, t_ref, table, shifts,
                        times, neg_times, energies, flat, shapes, h, nxt, pts)
    # the boundary first to a coarse tolerance: a target that a branch reaches beyond it needs
    # it no finer; only one between the two ends' changes has it refined
    for width in ((hi - lo) * BOUNDARY_COARSE, tol):
        a, b, la, lb = _boundary(lo, hi, la, lb, width, g, e_l, t_ref, table, times, neg_times, energies,
                                 clf, clf_shapes, h, nxt)
        c_stay = _change_at(a, g, e_l, t_lead, t_ref, table, times, neg_times, energies, flat, shapes, h, nxt, 0)
        if gap_change >= c_stay:
            return _root_on(lo, a, 0, g, e_l, gap_change, t_lead, t_ref, table, shifts, times, neg_times,
                            energies, flat, shapes, h, nxt, pts)
        c_pass = _change_at(b, g, e_l, t_lead, t_ref, table, times, neg_times, energies, flat, shapes, h, nxt, 4)
        if gap_change <= c_pass:
            return _root_on(b, hi, 4, g, e_l, gap_change, t_lead, t_ref, table, shifts, times, neg_times,
                            energies, flat, shapes, h, nxt, pts)
        lo, hi = a, b  # the refinement starts from the coarse bracket
    if gap + gap_change < 0.0:
        return b, 0
    return a, 1


@njit(cache=_CACHE)
def _boundary(a: float, b: float, la: float, lb: float, width: float, g: float, e_l: float, t_ref: float,
              table: np.ndarray, times: np.ndarray, neg_times: np.ndarray, energies: np.ndarray,
              clf: np.ndarray, clf_shapes: np.ndarray, h: np.ndarray,
              nxt: np.ndarray) -> tuple[float, float, float, float]:
    """The bracket [a, b] (logit(a) <= 0 < logit(b), values la, lb) narrowed to ``width`` by
    Illinois steps on the logit, then bisection if the steps run out."""
    side = 0
    for _ in range(int(table[15])):
        if b - a <= width:
            break
        e = a - la * (b - a) / (lb - la)
        if not a < e < b:
            e = 0.5 * (a + b)
        le = _logit_at(e, g, e_l, t_ref, table, times, neg_times, energies, clf, clf_shapes, h, nxt)
        if le > 0.0:
            if side == 1:
                la *= 0.5
            b, lb, side = e, le, 1
        else:
            if side == -1:
                lb *= 0.5
            a, la, side = e, le, -1
    while b - a > width:
        e = 0.5 * (a + b)
        le = _logit_at(e, g, e_l, t_ref, table, times, neg_times, energies, clf, clf_shapes, h, nxt)
        if le > 0.0:
            b, lb = e, le
        else:
            a, la = e, le
    return a, b, la, lb


@njit(cache=_CACHE)
def _root_on(lo: float, hi: float, first: int, g: float, e_l: float, gap_change: float, t_lead: float,
             t_ref: float, table: np.ndarray, shifts: np.ndarray, times: np.ndarray, neg_times: np.ndarray,
             energies: np.ndarray, flat: np.ndarray, shapes: np.ndarray, h: np.ndarray,
             nxt: np.ndarray, pts: np.ndarray) -> tuple[float, int]:
    """The budget in [lo, hi] whose change on the branch from output ``first`` is the target,
    and :func:`invert`'s flag (1 or 2 at an end).

    The bracket comes from the interval's ends and the budgets whose free-air laps are
    ``shifts`` seconds slower than the target asks (sorted, each once): the first of them
    whose change is at or below the target closes it, evaluated from the second up (the
    smallest budget only where the second already reaches the target). Then Anderson-Björck
    steps (regula falsi that scales down an end kept twice) until the distance to the root,
    estimated from the slope through the last two evaluations and confirmed by a row that
    distance's tolerance away, or the bracket is at most the tolerance.
    """
    tol, max_steps = table[14], int(table[15])
    # the ends and the guesses, sorted, each value once, into ``pts[:n]``
    pts[0], n = lo, 1
    for i in range(-1, shifts.shape[0]):
        e = hi if i < 0 else min(max(_energy_for_time(t_lead + gap_change + shifts[i], table, times,
                                                      neg_times, energies), lo), hi)
        j = n
        while j > 0 and pts[j - 1] > e:
            j -= 1
        if j > 0 and pts[j - 1] == e:
            continue
        for slot in range(n, j, -1):
            pts[slot] = pts[slot - 1]
        pts[j] = e
        n += 1
    k = -1
    fa = fb = 0.0
    # from the second point up: the smallest budget matters only where the second already
    # reaches the target (the change falls with the budget)
    for i in range(1, n):
        c = _change_at(pts[i], g, e_l, t_lead, t_ref, table, times, neg_times, energies, flat, shapes,
                       h, nxt, first) - gap_change
        if c <= 0.0:
            k, fb = i, c
            break
        fa = c
    if k < 0:  # every evaluated budget is short of the target: out of reach
        return hi, 1
    if k == 1:
        fa = _change_at(lo, g, e_l, t_lead, t_ref, table, times, neg_times, energies, flat, shapes,
                        h, nxt, first) - gap_change
        if fa <= 0.0:  # the target at or above the smallest budget's change
            return lo, 1 if fa < 0.0 else 2
    if fb == 0.0:
        return pts[k], 0
    a, b = pts[k - 1], pts[k]
    # fa > 0 > fb: Illinois inside [a, b], on the offsets from the target
    side = 0
    e_prev, f_prev = b, fb
    e = b
    for _ in range(max_steps):
        e = b - fb * (b - a) / (fb - fa)
        if not a < e < b:  # rounding at the ends of a tiny bracket
            e = 0.5 * (a + b)
        fe = _change_at(e, g, e_l, t_lead, t_ref, table, times, neg_times, energies, flat, shapes,
                        h, nxt, first) - gap_change
        if fe == 0.0:
            break
        # the distance to the root, from the slope through the last two evaluations; where it
        # is within the tolerance, one more row a tolerance away on the root's side confirms
        # it (a bent prediction can put the root further than the slope says)
        slope = (fe - f_prev) / (e - e_prev) if e != e_prev else 0.0
        if slope < 0.0 and fe < -slope * tol and -fe < -slope * tol:
            q = min(e + tol, b) if fe > 0.0 else max(e - tol, a)
            fq = _change_at(q, g, e_l, t_lead, t_ref, table, times, neg_times, energies, flat, shapes,
                            h, nxt, first) - gap_change
            if (fe > 0.0) != (fq > 0.0) or fq == 0.0:
                break
            e, fe = q, fq   # the root lies beyond q: go on from it
        e_prev, f_prev = e, fe
        # Anderson-Bjorck: an end kept twice has its value scaled down, so the next step
        # moves past the root instead of creeping up on it from one side
        if fe > 0.0:
            if side == 1:
                m = 1.0 - fe / fa
                fb *= m if m > 0.0 else 0.5
            a, fa = e, fe
            side = 1
        else:
            if side == -1:
                m = 1.0 - fe / fb
                fa *= m if m > 0.0 else 0.5
            b, fb = e, fe
            side = -1
        if b - a <= tol:
            e = b - fb * (b - a) / (fb - fa)
            break
    return e, 0


def constants(frontier_table: tuple[float, float, float, float, float, float], band: tuple[float, float],
              domain_lo: np.ndarray, domain_hi: np.ndarray, tol: float, max_steps: int,
              flat_out: float) -> np.ndarray:
    """The kernels' scalars in one array: the frontier table's (smallest budget, inverse step,
    largest budget, fastest and slowest lap, step), the design's band of free-air time
    differences, the domain's (gap, leader, follower) bounds, the inversion's tolerance and
    steps, and the flat-out budget (a lap uses no more)."""
    lo, hi = domain_lo, domain_hi
    return np.array([*frontier_table, band[0], band[1], lo[0], hi[0], lo[1], hi[1], lo[2], hi[2], tol,
                     float(max_steps), flat_out], dtype=np.float64)


def scratch_for(*shapes: np.ndarray, points: int = 0) -> np.ndarray:
    """Scratch rows for :func:`pair_lap` and :func:`invert`, of the widest layer's width among the
    networks and at least ``points`` (the inversion's first bracket: its two ends and guesses)."""
    width = max([3, points] + [int(s[:, 1].max()) for s in shapes if s.shape[0]])
    return np.empty((3, width))


def pack_layers(layers: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The folded layers (each (inputs + 1, outputs), bias last) as the kernel's flat array
    (each layer transposed: an output's weights together) and shapes; no layers give an empty
    array and no shapes (a surrogate's classifier when it is in one part)."""
    if not layers:
        return np.zeros(0), np.zeros((0, 2), dtype=np.int64)
    flat = np.concatenate([np.ascontiguousarray(np.asarray(m, dtype=np.float64).T).ravel() for m in layers])
    shapes = np.array([[m.shape[0] - 1, m.shape[1]] for m in layers], dtype=np.int64)
    return flat, shapes


__all__ = ["constants", "invert", "pack_layers", "pair_lap", "residual_row", "scratch_for"]

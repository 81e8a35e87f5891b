"""The surrogate lap model's compiled kernels: a pair's lap and the inversion.

:class:`lapmodel.transition.SurrogateLapModel` asks :func:`pair_lap` for every lap of two
cars close together and :func:`invert` for the follower's budget of a gap-change target (at
about a third of a shipped race's car-laps). In numpy each network row costs a handful of
calls of about a microsecond each; compiled with numba, each is one call: the frontier's
table look-ups, the network row by row (one for a lap, about six for the inversion) and the
bracket's bookkeeping. ``_lap_time`` and ``_energy_for_time`` are the compiled twins of
:class:`lapmodel.transition.FreeAirLapModel`'s table look-ups, the same arithmetic.

The kernels evaluate the same folded network as :class:`lapmodel.surrogate.model.Surrogate`
(input and output scalers inside the first and last layers), row by row, so a row's result
never depends on what else is evaluated. Their sums run in another order than numpy's matrix
products and their tanh goes through one exp: the residuals differ from numpy's by rounding
(about 1e-15), far below the root-find's tolerance. The race's laps and the inversion use
this one network row, so the inversion's root is of the prediction the race uses.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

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
             nxt: np.ndarray, n_last: int) -> None:
    """The network's first ``n_last`` outputs (residuals, s and battery fraction) at one row,
    into ``nxt``.

    ``flat`` holds the folded layers one after the other, each (outputs, inputs + 1) in
    row-major order (an output's weights together, its bias last); ``shapes`` their (inputs,
    outputs); ``h`` is scratch. Each output's sum may be reassociated (so it vectorises): the
    order is fixed by the compiled code, the same for every row and every call."""
    h[0], h[1], h[2] = g, e_l, e_f
    off = 0
    n_layers = shapes.shape[0]
    for k in range(n_layers):
        n_in, n_out = shapes[k, 0], shapes[k, 1]
        n_used = n_last if k == n_layers - 1 else n_out
        for j in range(n_used):
            row = off + j * (n_in + 1)
            acc = 0.0
            for i in range(n_in):
                acc += h[i] * flat[row + i]
            nxt[j] = acc + flat[row + n_in]
        if k < n_layers - 1:
            for j in range(n_out):
                h[j] = _tanh(nxt[j])
        off += (n_in + 1) * n_out


@njit(cache=_CACHE)
def _residual_gap(g: float, e_l: float, e_f: float, flat: np.ndarray, shapes: np.ndarray,
                  h: np.ndarray, nxt: np.ndarray) -> float:
    """The network's follower residual minus its leader residual (outputs 1 and 0), s."""
    _forward(g, e_l, e_f, flat, shapes, h, nxt, 2)
    return nxt[1] - nxt[0]


@njit(cache=_CACHE)
def _change_at(e: float, g: float, e_l: float, t_lead: float, t_ref: float, table: np.ndarray,
               times: np.ndarray, neg_times: np.ndarray, energies: np.ndarray, flat: np.ndarray,
               shapes: np.ndarray, h: np.ndarray, nxt: np.ndarray) -> float:
    """The predicted gap change of follower budget ``e``: its own free-air lap plus the
    residuals at the budget moved inside the design's band around ``t_ref``."""
    t = _lap_time(e, table, times)
    lo_t, hi_t = t_ref + table[6], t_ref + table[7]
    if lo_t <= t <= hi_t:
        e_in = e
    else:
        e_in = _energy_for_time(lo_t if t < lo_t else hi_t, table, times, neg_times, energies)
    return t - t_lead + _residual_gap(g, e_l, e_in, flat, shapes, h, nxt)


@njit(cache=_CACHE)
def pair_lap(gap: float, leader_energy: float, follower_energy: float, table: np.ndarray, times: np.ndarray,
             neg_times: np.ndarray, energies: np.ndarray, flat: np.ndarray, shapes: np.ndarray,
             scratch: np.ndarray) -> tuple[float, float, float, float, bool]:
    """A pair's lap at a gap inside the domain's largest: (leader's and follower's lap time,
    their energies used, clamped), as ``lapmodel.transition.SurrogateLapModel.lap`` states it.

    The free-air laps of the budgets as given, plus the residuals at the inputs clamped into
    the domain, with the follower's budget moved onto the design's band of free-air time
    differences where it lies outside."""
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
    _forward(g, e_l, e_f, flat, shapes, h, nxt, 4)
    # a lap never uses more than its budget (the game's energy constraint)
    return (t_l + nxt[0], t_f + nxt[1], min(max(u_l + nxt[2], 0.0), leader_energy),
            min(max(u_f + nxt[3], 0.0), follower_energy), clamped)


@njit(cache=_CACHE)
def invert(gap: float, leader_energy: float, gap_change: float, table: np.ndarray, shifts: np.ndarray,
           times: np.ndarray, neg_times: np.ndarray, energies: np.ndarray, flat: np.ndarray,
           shapes: np.ndarray) -> tuple[float, int]:
    """The follower's budget whose predicted change is ``gap_change``, and a flag: 0 found,
    1 clamped to an end of the domain with the target strictly beyond it, 2 at an end exactly.

    ``table`` holds the scalars (:func:`constants`), ``times``, ``neg_times`` and ``energies``
    the free-air frontier's table, ``flat`` and ``shapes`` the network (:func:`pack_layers`).
    The gap and the leader's budget are clamped into the domain for the residuals.

    The bracket comes from the domain's ends and the budgets whose free-air laps are
    ``shifts`` seconds slower than the target asks (sorted, each once): the first of them
    whose change is at or below the target closes it, evaluated from the second up (the
    smallest budget only where the second already reaches the target). Then Anderson-Björck
    steps (regula falsi that scales down an end kept twice) until the distance to the root,
    estimated from the slope through the last two evaluations, or the bracket is at most the
    tolerance.
    """
    g = min(max(gap, table[8]), table[9])
    e_l = min(max(leader_energy, table[10]), table[11])
    lo, hi, tol, max_steps = table[12], table[13], table[14], int(table[15])
    t_lead = _lap_time(max(leader_energy, table[0]), table, times)
    t_ref = _lap_time(max(e_l, table[0]), table, times)
    width = 3
    for k in range(shapes.shape[0]):
        width = max(width, shapes[k, 1])
    h, nxt = np.empty(width), np.empty(width)
    n = 2 + shifts.shape[0]
    pts = np.empty(n)
    pts[0], pts[1] = lo, hi
    for i in range(shifts.shape[0]):
        e = _energy_for_time(t_lead + gap_change + shifts[i], table, times, neg_times, energies)
        pts[2 + i] = min(max(e, lo), hi)
    pts = np.unique(pts)  # sorted
    k = -1
    fa = fb = 0.0
    # from the second point up: the smallest budget matters only where the second already
    # reaches the target (the change falls with the budget)
    for i in range(1, pts.shape[0]):
        c = _change_at(pts[i], g, e_l, t_lead, t_ref, table, times, neg_times, energies, flat, shapes,
                       h, nxt) - gap_change
        if c <= 0.0:
            k, fb = i, c
            break
        fa = c
    if k < 0:  # every evaluated budget is short of the target: out of reach
        return hi, 1
    if k == 1:
        fa = _change_at(lo, g, e_l, t_lead, t_ref, table, times, neg_times, energies, flat, shapes,
                        h, nxt) - gap_change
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
                        h, nxt) - gap_change
        if fe == 0.0:
            break
        # the distance to the root, from the slope through the last two evaluations
        slope = (fe - f_prev) / (e - e_prev) if e != e_prev else 0.0
        if slope < 0.0 and fe < -slope * tol and -fe < -slope * tol:
            break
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


def scratch_for(shapes: np.ndarray) -> np.ndarray:
    """Two scratch rows for :func:`pair_lap`, of the widest layer's width."""
    return np.empty((2, max(3, int(shapes[:, 1].max()))))


def pack_layers(layers: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The folded layers (each (inputs + 1, outputs), bias last) as the kernel's flat array
    (each layer transposed: an output's weights together) and shapes."""
    flat = np.concatenate([np.ascontiguousarray(np.asarray(m, dtype=np.float64).T).ravel() for m in layers])
    shapes = np.array([[m.shape[0] - 1, m.shape[1]] for m in layers], dtype=np.int64)
    return flat, shapes


__all__ = ["constants", "invert", "pack_layers", "pair_lap", "scratch_for"]

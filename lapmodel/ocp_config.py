"""The lap problem's settings (:class:`OCPConfig`), apart from :mod:`lapmodel.ocp`.

Loading a shipped or cached frontier needs the default settings for its physics hash but
not CasADi, which :mod:`lapmodel.ocp` imports; ``lapmodel.ocp.OCPConfig`` is this class.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class OCPConfig:
    """Discretisation and solver settings of the lap problem.

    Attributes:
        v_min: lower speed bound, m/s (keeps dt/ds finite).
        v_max: upper speed bound, m/s.
        psi_max: bound on the heading relative to the centreline, rad.
        edge_margin: extra distance kept from the track edges beyond half the car, m.
        brake_force_max: bound on each friction-brake force, N (grip binds first).
        control_smoothing: weight of the squared (scaled) control changes per node in the
            objective, at ds = 10 m (scaled as 1/ds); damps the trapezoidal rule's odd-even
            control oscillation at a cost of about 20 ms of lap time.
        energy_weight: objective weight of the energy used (fraction), against the lap
            time in units of 100 s: 1e-3 values a whole battery at 0.1 s (1 ms per 1 %). Without it a lap
            whose budget does not bind has no preferred energy (regenerating and friction
            braking on the rear axle cost the same time); with it the flat-out energy is the
            least energy that reaches the minimum time (to about a millisecond).
        tol: IPOPT tolerance on the scaled problem.
        max_iter: IPOPT iteration limit (of the monotone retry).
        adaptive_max_iter: iteration limit of the first, adaptive-barrier attempt.
        print_level: IPOPT verbosity (0 silent).
    """

    v_min: float = 5.0
    v_max: float = 100.0
    psi_max: float = 0.6
    edge_margin: float = 0.0
    brake_force_max: float = 4e4
    control_smoothing: float = 1e-5
    energy_weight: float = 1e-3
    tol: float = 1e-8
    max_iter: int = 1000
    adaptive_max_iter: int = 150
    print_level: int = 0

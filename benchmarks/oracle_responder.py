"""Set-up cost of the double oracle's best-response NLP, against CasADi's own derivatives.

Each support size of the rival's mixture has its own NLP (lapmodel.nash.mixture), solved in
three IPOPT modes (warm, local, cold). The baseline lets ``nlpsol`` generate the gradient,
Jacobian and Hessian for each mode, as CasADi does by default; the responder builds them
once, the Jacobian block by block, and hands them to every mode. Both are built in this
process on the same NLP, and one cold solve from the same start checks that the answers agree.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/oracle_responder.py --sizes 1 3 --ds 20
"""

from __future__ import annotations

import argparse
import time

import casadi as ca
import numpy as np

from lapmodel.nash.lap_game import load_game_params
from lapmodel.nash.mixture import MixtureResponder
from lapmodel.nash.plans import PairingModel, plan_from_solution
from lapmodel.ocp import LapOCP
from lapmodel.track.circuit import load_track
from lapmodel.vehicle import load_vehicle

MODES = ("warm", "local", "cold")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 3], help="support sizes of the rival mixture")
    parser.add_argument("--ds", type=float, default=20.0, help="grid spacing, m")
    args = parser.parse_args()
    track, vehicle, params = load_track("zandvoort", args.ds), load_vehicle("inmotion"), load_game_params()
    ocp = LapOCP(track, vehicle)
    lap_a, lap_b = ocp.solve(0.053), ocp.solve(0.048)
    pm = PairingModel(track, vehicle, params, True, -0.2, (0.053, 0.048), (700.0, 700.0))
    a = plan_from_solution(lap_a, 0, track, vehicle, "A", t0=0.0)
    b = plan_from_solution(lap_b, 1, track, vehicle, "B", t0=-0.2)
    print(f"Zandvoort, ds {args.ds:g} m: car B's best response to k plans of car A, three IPOPT modes")
    print(f"{'k':>3} {'baseline s':>11} {'shared s':>9} {'ratio':>6}   cold solve from one start: objectives")
    for size in args.sizes:
        mr = MixtureResponder(pm, 1, size)
        start = time.perf_counter()
        for mode in MODES:  # the responder's own options, CasADi's own derivatives
            ca.nlpsol(f"base_{mode}", "ipopt", mr._nlp, {"ipopt": mr.ipopt_options(mode), "print_time": False})
        baseline = time.perf_counter() - start
        start = time.perf_counter()
        for mode in MODES:
            mr._solver(mode)
        shared = time.perf_counter() - start
        rivals, q = [a] * size, np.full(size, 1.0 / size)
        x0 = mr.start_from(b, rivals)
        ours = mr.solve(rivals, q, x0, "cold")
        theirs = ca.nlpsol("check", "ipopt", mr._nlp, {"ipopt": mr.ipopt_options("cold"), "print_time": False})
        ref = theirs(x0=x0, p=mr.p_value(rivals, q), lbx=mr.lbx, ubx=mr.ubx, lbg=mr.lbg, ubg=mr.ubg)
        print(f"{size:3d} {baseline:11.1f} {shared:9.1f} {baseline / shared:6.1f}   "
              f"shared {ours.objective:.6f} ({ours.iterations} it), CasADi's {float(ref['f']):.6f} "
              f"({theirs.stats()['iter_count']} it)")


if __name__ == "__main__":
    main()

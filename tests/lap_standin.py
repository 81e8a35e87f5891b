"""A closed-form stand-in for the Nash lap game, for tests of the dataset and surrogate
machinery only (never shipped as data): free-air laps from a smooth frontier, a slipstream
gain of the follower that fades with the gap, and a small leader penalty."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from lapmodel.frontier import Frontier
from lapmodel.surrogate.dataset import Task, failed_row


def standin_lap_time(e: np.ndarray) -> np.ndarray:
    """Free-air lap time: 133 s at 3 %, 97.8 s at 9 %, 94.5 s at 11 %."""
    return 80.0 + 1.6 / np.asarray(e, dtype=float)


def standin_frontier() -> Frontier:
    """The stand-in's free-air lap time as a Frontier (flat out at 20 %)."""
    e = np.linspace(0.03, 0.20, 69)
    return Frontier(e, standin_lap_time(e), 0.20, float(standin_lap_time(0.20)), 17.0, "standin")


@dataclass(frozen=True)
class StandinSolve:
    """Solves a task in closed form; fails (a row with its status) when ``fail_every`` divides the id."""

    fail_every: int = 0

    def __call__(self, task: Task) -> dict:
        if self.fail_every and task.sample_id % self.fail_every == 0:
            return failed_row(task, "error: Maximum_Iterations_Exceeded", "stand-in failure", 3000, 0.0)
        g, el, ef = task.gap_s, task.leader_energy, task.follower_energy
        tl0, tf0 = float(standin_lap_time(el)), float(standin_lap_time(ef))
        slip = 0.4 * np.exp(-g / 0.6)
        tl, tf = tl0 + 0.05 * np.exp(-g / 0.3), tf0 - slip
        noise = 0.001 * task.repeat  # repeats differ a little, like warm starts do
        return {**asdict(task), "status": "solved", "lap_time_leader_s": tl,
                "lap_time_follower_s": tf + noise, "energy_used_leader": el,
                "energy_used_follower": ef - 0.0005 * slip, "gap_after_s": g + tf + noise - tl,
                "free_lap_time_leader_s": tl0, "free_lap_time_follower_s": tf0,
                "free_energy_used_leader": el, "free_energy_used_follower": ef,
                "iterations": 10, "nash_gap_s": 0.0, "solve_time_s": 0.0, "message": ""}


@dataclass(frozen=True)
class StandinStackelberg:
    """:class:`StandinSolve` as Stackelberg rows: the leader A, the order changed where the
    follower ends ahead, a certificate of zeros, no delay; fails as StandinSolve does."""

    fail_every: int = 0

    def __call__(self, task: Task) -> dict:
        if self.fail_every and task.sample_id % self.fail_every == 0:
            return failed_row(task, "error: no_answer", "stand-in failure", -1, 0.0, "stackelberg")
        row = StandinSolve()(task)
        return {**row, "iterations": -1, "nash_gap_s": float("nan"), "leader": "A",
                "order_change": bool(row["gap_after_s"] < 0), "commitment": "single-car",
                "follower_regret_s": 0.0, "leader_gain_best_s": -0.5, "follower_violation": 1e-6,
                "pool_size": 3, "rounds": 3, "leader_plan_time_s": row["lap_time_leader_s"], "leader_delay_s": 0.0,
                "leader_overrun": 0.0, "leader_excess_time_s": 0.0, "leader_dtde_s": 300.0, "follower_delay_s": 0.0}


@dataclass(frozen=True)
class StandinJump:
    """Stackelberg stand-in rows whose outcome jumps where the follower passes: where the
    smooth stand-in's follower ends ahead, it gains ``jump_s`` more (the leader's defence
    beaten) and the leader loses a fifth of that, so the gap at the line drops by 1.2 ×
    ``jump_s`` across the boundary."""

    jump_s: float = 0.5
    fail_every: int = 0

    def __call__(self, task: Task) -> dict:
        row = StandinStackelberg(self.fail_every)(task)
        if row["status"] != "solved" or not row["order_change"]:
            return row
        tl = row["lap_time_leader_s"] + 0.2 * self.jump_s
        tf = row["lap_time_follower_s"] - self.jump_s
        return {**row, "lap_time_leader_s": tl, "lap_time_follower_s": tf, "leader_plan_time_s": tl,
                "gap_after_s": task.gap_s + tf - tl}

"""Tournaments: every pair of strategies, both starting seats, many seeds.

For each pair (including a strategy against itself) ``races`` races are played on the
file's two starting seats: race ``r`` uses seed ``s_{r // 2}`` and puts the pair in seat
order (a, b) when ``r`` is even and (b, a) when odd, so each seed is raced from both seats
(paired comparison: the seats, not the luck, differ). Seeds are drawn from the file's seed
by a SeedSequence, the same for every pair.

Win rates are "row beats column" with Wilson 95 % score intervals; a race that no car
finishes counts for neither. ``second_starter_win_rate`` is, per strategy, the share of
its races against itself won by the car that started second (the paper's headline: a
competitor-aware policy wins from behind; ζ against ζ keeps the starting order).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lapmodel.errors import InputError
from lapmodel.files import write_parquet, write_via
from racesim.parallel import Executor
from racesim.results import head_to_head
from racesim.scenario import Scenario, TournamentSpec

if TYPE_CHECKING:
    from racesim.race_setup import RaceSetup

Z95 = 1.959963984540054  # standard normal quantile of 0.975

# The files' columns as (name, Arrow type): pyarrow loads only to write them, so a tournament's
# workers never import it and its own process does so while they race.
CELL_COLUMNS: tuple[tuple[str, str], ...] = (
    ("row", "string"), ("column", "string"), ("wins", "int64"), ("races", "int64"),
    ("win_rate", "float64"), ("ci95_lo", "float64"), ("ci95_hi", "float64"))
RACE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("seat0", "string"), ("seat1", "string"), ("seed", "int64"), ("winner_seat", "int8"),
    ("gap_s", "float64"))
"""races.parquet: one row per race."""


@dataclass(frozen=True)
class RaceJob:
    """A batch of races of one pairing (picklable: runs in a worker process)."""

    scenario: Scenario
    seats: tuple[str, str]
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class RaceOutcome:
    """Who won one tournament race, from the seats' point of view."""

    seats: tuple[str, str]
    seed: int
    winner_seat: int
    """0 or 1; -1 when no car finished."""
    gap_s: float
    """Race time of seat 1 minus seat 0 (> 0: seat 0 won); nan unless both finished."""


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (nan, nan when n = 0).

    >>> lo, hi = wilson(50, 100); round(lo, 3), round(hi, 3)
    (0.404, 0.596)
    """
    if n == 0:
        return math.nan, math.nan
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # at k = 0 (k = n) the end is 0 (1) exactly, not what rounding leaves of centre -+ half
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def tournament_seeds(seed: int, count: int) -> list[int]:
    """``count`` race seeds drawn deterministically from the file's seed."""
    state = np.random.SeedSequence(seed).generate_state(max(count, 1), dtype=np.uint32)
    return [int(s) for s in state[:count]]


JOB_RACES = 64
"""Races of one job: run side by side (racesim.batch), so a policy answers up to this many
lap starts in one call, while a tournament of 1000 races a pair still has hundreds of jobs
to share among its workers."""


def plan(scenario: Scenario, races: int, batch: int = JOB_RACES) -> list[RaceJob]:
    """The jobs of a tournament, in a fixed order."""
    spec = _tournament(scenario)
    if len(scenario.cars) != 2:
        raise InputError(f"{scenario.source}: cars: a tournament races two seats, got {len(scenario.cars)} cars")
    if races < 1:
        raise InputError(f"--races: must be >= 1, got {races!r}")
    names = spec.strategies
    seeds = tournament_seeds(scenario.race.seed, (races + 1) // 2)
    jobs = []
    for i, a in enumerate(names):
        for b in names[i:]:
            order = [((a, b) if r % 2 == 0 else (b, a), seeds[r // 2]) for r in range(races)]
            for seats in ((a, b), (b, a)) if a != b else ((a, a),):
                picked = tuple(s for o, s in order if o == seats)
                for lo in range(0, len(picked), batch):
                    jobs.append(RaceJob(scenario, seats, picked[lo:lo + batch]))
    return jobs


@functools.lru_cache(maxsize=4)
def _setup(scenario: Scenario) -> RaceSetup:
    from racesim.setup_cache import prepare_cached

    return prepare_cached(scenario)  # kept on disk: a worker started afresh reads it


def prepare_here(scenario: Scenario) -> None:
    """Prepare the tournament's physics in this process, once: workers made as copies of
    this process afterwards (``ProcessPoolExecutor(inherit=True)``) start with it."""
    _setup(scenario)


def play(job: RaceJob) -> list[RaceOutcome]:
    """Run a job's races (in whatever process the executor chose)."""
    from racesim.batch import run_races
    from strategies.registry import make_strategy

    setup = _setup(job.scenario)  # the physics; the seats bring their own strategies
    out = []
    # side by side: a policy's decisions of all the job's races are asked for in batches
    logs = run_races([(setup, [make_strategy(s) for s in job.seats], seed) for seed in job.seeds], lap_rows=False)
    for seed, log in zip(job.seeds, logs, strict=True):
        duel = head_to_head(log.results, 0, 1)
        winner = (0 if duel.ahead else 1) if duel.decided else -1
        out.append(RaceOutcome(job.seats, seed, winner, duel.gap_s))
    return out


def run_tournament(scenario: Scenario, races: int, executor: Executor,
                   on_progress: Callable[[int], None] | None = None,
                   meanwhile: Callable[[], object] | None = None) -> dict[str, Any]:
    """Play the tournament and summarise it (see the module docstring).

    ``meanwhile`` is called once the races are handed to the executor and before their
    results are read: this process's own work while workers race (with an in-process
    executor the races run as their results are read, so it comes first).
    """
    names = _tournament(scenario).strategies
    jobs = plan(scenario, races)
    outcomes: list[RaceOutcome] = []
    results = executor.map(play, jobs)
    if meanwhile is not None:
        meanwhile()
    for batch in results:
        outcomes.extend(batch)
        if on_progress is not None:
            on_progress(len(batch))
    return summarise(names, outcomes)


def _tournament(scenario: Scenario) -> TournamentSpec:
    if scenario.tournament is None:
        raise InputError(f"{scenario.source}: tournament: missing section ([tournament] strategies = [...])")
    return scenario.tournament


def summarise(names: tuple[str, ...], outcomes: list[RaceOutcome]) -> dict[str, Any]:
    """Win matrix (row beats column), Wilson intervals, counts, second-starter rates."""
    idx = {n: i for i, n in enumerate(names)}
    m = len(names)
    wins = [[0] * m for _ in range(m)]
    count = [[0] * m for _ in range(m)]
    self_wins_second = [0] * m
    self_races = [0] * m
    for o in outcomes:
        a, b = idx[o.seats[0]], idx[o.seats[1]]
        if a == b:
            self_races[a] += 1
            self_wins_second[a] += o.winner_seat == 1
            count[a][a] += 1
            continue
        count[a][b] += 1
        count[b][a] += 1
        if o.winner_seat == 0:
            wins[a][b] += 1
        elif o.winner_seat == 1:
            wins[b][a] += 1
    rate = [[wins[i][j] / count[i][j] if i != j and count[i][j] else math.nan for j in range(m)]
            for i in range(m)]
    ci = [[list(wilson(wins[i][j], count[i][j])) if i != j else [math.nan, math.nan] for j in range(m)]
          for i in range(m)]
    second = {n: (self_wins_second[i] / self_races[i] if self_races[i] else math.nan)
              for n, i in idx.items()}
    second_ci = {n: list(wilson(self_wins_second[i], self_races[i])) for n, i in idx.items()}
    return {"strategies": list(names), "win_rate": rate, "ci95": ci, "wins": wins, "races": count,
            "second_starter_win_rate": second, "second_starter_ci95": second_ci,
            "total_races": len(outcomes),
            "unfinished_races": sum(o.winner_seat < 0 for o in outcomes),
            "outcomes": outcomes}


def write_outputs(result: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """tournament.parquet (one row per cell), races.parquet (one per race), heatmap.png."""
    out = Path(out_dir)
    names = result["strategies"]
    from lapmodel.arrow_columns import arrow_schema, arrow_table  # lazy: pyarrow

    rows: dict[str, list] = {k: [] for k, _ in CELL_COLUMNS}
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            for k, v in (("row", a), ("column", b), ("wins", result["wins"][i][j]),
                         ("races", result["races"][i][j]), ("win_rate", result["win_rate"][i][j]),
                         ("ci95_lo", result["ci95"][i][j][0]), ("ci95_hi", result["ci95"][i][j][1])):
                rows[k].append(v)
    races = {"seat0": [o.seats[0] for o in result["outcomes"]],
             "seat1": [o.seats[1] for o in result["outcomes"]],
             "seed": [o.seed for o in result["outcomes"]],
             "winner_seat": [o.winner_seat for o in result["outcomes"]],
             "gap_s": [o.gap_s for o in result["outcomes"]]}
    paths = [write_parquet(arrow_table(rows, arrow_schema(CELL_COLUMNS)), out / "tournament.parquet",
                           compression="zstd"),
             write_parquet(arrow_table(races, arrow_schema(RACE_COLUMNS)), out / "races.parquet",
                           compression="zstd"),
             _heatmap(result, out / "heatmap.png")]
    return paths


def load_output_writers() -> None:
    """Import what the outputs are written with: pyarrow's Parquet writer and matplotlib
    (half a second or more), for a process to do while its workers race."""
    import pyarrow.parquet  # noqa: F401

    import lapmodel.arrow_columns  # noqa: F401

    load_plotting()


def load_plotting() -> None:
    """Import what the heatmap draws with (matplotlib: half a second or more)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401


def _heatmap(result: dict[str, Any], path: Path) -> Path:
    load_plotting()
    import matplotlib.pyplot as plt

    from strategies.registry import short_names

    names = short_names(result["strategies"])
    data = np.array(result["win_rate"], dtype=float)
    fig, ax = plt.subplots(figsize=(1.2 * len(names) + 2.5, 1.0 * len(names) + 1.8))
    im = ax.imshow(data, vmin=0.0, vmax=1.0, cmap="RdBu")
    ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("column (opponent)")
    ax.set_ylabel("row (wins against column)")
    for i in range(len(names)):
        for j in range(len(names)):
            txt = "—" if i == j else f"{data[i, j]:.2f}\n[{result['ci95'][i][j][0]:.2f}, {result['ci95'][i][j][1]:.2f}]"
            dark = i != j and abs(data[i, j] - 0.5) > 0.3  # white text on the saturated cells
            ax.text(j, i, txt, ha="center", va="center", fontsize=7, color="white" if dark else "black")
    fig.colorbar(im, ax=ax, label="win rate")
    ax.set_title(f"row beats column (Wilson 95 %), {_races_per_pair(result['races'])}")
    fig.tight_layout()
    try:
        write_via(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120, metadata={"Software": None}))
    finally:
        plt.close(fig)
    return path


def _races_per_pair(races: list[list[int]]) -> str:
    """``"20 races per pair"``, or the range when unfinished races made the cells differ.

    >>> _races_per_pair([[0, 20], [20, 0]]), _races_per_pair([[0, 19], [20, 0]])
    ('20 races per pair', '19-20 races per pair')
    """
    off = [n for i, row in enumerate(races) for j, n in enumerate(row) if i != j]
    if not off:
        return "no pairs"
    lo, hi = min(off), max(off)
    return f"{lo} races per pair" if lo == hi else f"{lo}-{hi} races per pair"

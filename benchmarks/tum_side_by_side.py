"""Side by side: microseconds per car-lap of racesim's races and of TUM's race simulation.

TUM's simulator is Heilmeier et al.'s open race simulation (github.com/TUMFTM/race-simulation,
LGPL-3.0): a lap-wise discretised Formula 1 race, all cars advanced one lap per step with
NumPy arrays (lap times from tyre degradation and fuel mass, DRS, overtaking, pit stops). It
is not part of this repository and is never copied into it: the benchmark imports it from
the checkout given with ``--tum`` (``git clone https://github.com/TUMFTM/race-simulation``).

What is timed, both sides in the same process, one core, CPU time (time.process_time), best
of several batches, the batches of the two simulators alternating so that a disturbance of
the machine falls on both:

* racesim: the three races of benchmarks/race_throughput.py (Zandvoort, 45 laps), run as
  there: ``Race(setup, make_strategies(scenario), seed=i).run()`` with the setup prepared
  once. Car-laps are the rows of the race's lap log. A fourth row races the same circuit as
  TUM's file, Spielberg (scenarios/spielberg-50.toml: zeta in both cars on free air, over
  TUM's number of laps), beside TUM's 2-driver race: the same circuit side by side. It is
  free air only (the one surrogate is Zandvoort's), and a free-air car-lap costs the same
  on any circuit (a table look-up), so it shows the circuit, not a different cost.
* TUM: one parameter file of theirs (default pars_Spielberg_2019.ini, the one their
  main_racesim.py runs; 71 laps, 20 drivers, no FCY phases or retirements in the file),
  deterministic as in their main_racesim.py defaults: no probabilistic influences, no
  random events, no VSE (each driver drives the strategy written in the file). Two races:
  the two drivers at the front of the grid only (the 2-car rows), and the full field (the
  20-car row). The file is parsed once with their import_pars; for every race their Race
  object is built from the parsed parameters (as their race_handle does), and then only
  ``Race.simulate_race()`` is timed: that is their race logic, including the plausibility
  checks it ends with. A second TUM column adds the construction of the Race object, which
  is what the racesim column contains too (its Race and fresh strategies every race).
  Car-laps are the laps actually driven: the finite lap times (lapped cars do not drive the
  last lap(s)). Nothing is printed, plotted or written by TUM's code on this path. The
  2-driver race is timed beside each 2-car row, and every row shows the best of all those
  timings, so that one disturbed batch of TUM's does not flatter one row's ratio.

How TUM's code is made to run on Python 3.11 / NumPy 2 without editing its files (all done
at import time, in memory, and reported in the output):

1. Its package is also called ``racesim``. Our ``racesim`` is imported first; while TUM's
   modules are imported, our entries in sys.modules are set aside, and afterwards TUM's
   are taken out of sys.modules again and ours put back. TUM's modules keep references to
   each other, so they keep working; nothing of theirs stays importable by name.
2. The package __init__ files of ``racesim``, ``racesim.src``, ``racesim_basic`` and
   ``racesim_basic.src`` are not run (empty namespace modules stand in for them): they import
   every module, among them TensorFlow (the VSE) and cvxpy (the basic strategy optimiser),
   which the race does not use.
3. ``racesim.src.vse_supervised`` and ``racesim.src.vse_reinforcement`` (``import tensorflow``)
   are replaced by stub modules whose class names are None; the VSE is off (vse_paths=None),
   so the race never reaches them.

No NumPy alias shims (np.float, np.int, ...) are needed: the only uses of removed aliases in
their code are in the result-table printing and the VSE, which this path does not call. The
race runs with NumPy's warnings turned into errors once, in the warm-up, to show it is clean.
Their other imports (NumPy, SciPy, pandas, matplotlib) are the ones in this venv.

``--batch N`` adds racesim's races run side by side (racesim.batch.run_races: N races at
once, their policies' decisions asked for in batches; 20-car races: N / 5), timed in the
same alternating rounds, and their ratio to TUM's.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/tum_side_by_side.py --tum /path/to/race-simulation [--batch 256]
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import importlib
import subprocess
import sys
import time
import types
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from race_throughput import SCENARIO, configurations

from racesim.race import Race, make_strategies, prepare
from racesim.scenario import Scenario, load_scenario

SPIELBERG = Path(__file__).resolve().parents[1] / "scenarios" / "spielberg-50.toml"

CLONE_HINT = "git clone https://github.com/TUMFTM/race-simulation"
# racesim configuration -> the TUM race beside it
TUM_FOR = {"zeta-free": "two", "shipped": "two", "twenty": "full", "spielberg": "two"}
SHIMS = ("TUM's `racesim` loaded under a sys.modules swap (name clash with ours)",
         "package __init__ files of racesim, racesim.src, racesim_basic(.src) not run",
         "racesim.src.vse_supervised / vse_reinforcement stubbed (TensorFlow; VSE off)",
         "no NumPy alias shims needed on this path")


@dataclass(frozen=True)
class Tum:
    """TUM's race class and parameter reader, imported from a checkout."""

    race_cls: type
    import_pars: Any
    path: Path


def _namespace(name: str, path: Path) -> types.ModuleType:
    """A package module that finds its submodules in ``path`` without running its __init__."""
    module = types.ModuleType(name)
    module.__path__ = [str(path)]
    return module


def load_tum(tum: Path) -> Tum:
    """Import TUM's Race and import_pars from the checkout ``tum``, leaving sys.modules as it was."""
    ours = {k: sys.modules.pop(k) for k in list(sys.modules) if k == "racesim" or k.startswith("racesim.")}
    before = set(sys.modules)
    stubs: set[str] = set()
    for name, sub in (("racesim", "racesim"), ("racesim.src", "racesim/src"),
                      ("racesim_basic", "racesim_basic"), ("racesim_basic.src", "racesim_basic/src")):
        sys.modules[name] = _namespace(name, tum / sub)
        stubs.add(name)
    for mod, cls in (("vse_supervised", "VSE_SUPERVISED"), ("vse_reinforcement", "VSE_REINFORCEMENT")):
        stub = types.ModuleType(f"racesim.src.{mod}")
        setattr(stub, cls, None)
        sys.modules[stub.__name__] = stub
        stubs.add(stub.__name__)
    sys.path.insert(0, str(tum))
    try:
        race_mod = importlib.import_module("racesim.src.race")
        pars_mod = importlib.import_module("racesim.src.import_pars")
    finally:
        sys.path.remove(str(tum))
        for k in set(sys.modules) - before:  # TUM's modules and the stubs leave sys.modules
            file = getattr(sys.modules[k], "__file__", None)
            if k in stubs or (file and Path(file).resolve().is_relative_to(tum)):
                del sys.modules[k]
        sys.modules.update(ours)
    return Tum(race_cls=race_mod.Race, import_pars=pars_mod.import_pars, path=tum)


def tum_commit(tum: Path, given: str | None) -> str:
    """The commit of the checkout: ``given``, else git's HEAD if ``tum`` is a clone's top level."""
    if given:
        return f"{given} (given with --tum-commit)"
    try:
        top = subprocess.run(["git", "-C", str(tum), "rev-parse", "--show-toplevel", "HEAD"],
                             capture_output=True, text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git clone; pass --tum-commit)"
    if len(top) != 2 or Path(top[0]).resolve() != tum.resolve():
        return "unknown (not a git clone; pass --tum-commit)"
    return top[1]


def tum_races(tum: Tum, pars_file: str) -> dict[str, tuple[str, dict[str, Any]]]:
    """TUM's two races, by key: (what it is, in words; parsed parameters)."""
    full, _ = tum.import_pars(use_print=False, use_vse=False, race_pars_file=pars_file,
                              mcs_pars_file="pars_mcs.ini")
    events = full["event_pars"]
    if events["fcy_data"]["phases"] or events["retire_data"]["retirements"]:
        raise SystemExit(f"{pars_file} has FCY phases or retirements; choose a file without events")
    two = copy.deepcopy(full)
    grid = sorted(two["race_pars"]["participants"], key=lambda d: two["driver_pars"][d]["p_grid"])
    two["race_pars"]["participants"] = grid[:2]
    name = f"{full['track_pars']['name']} {full['race_pars']['season']}"
    n = len(full["race_pars"]["participants"])
    return {"two": (f"{name}, 2 drivers ({', '.join(grid[:2])})", two),
            "full": (f"{name}, {n} drivers", full)}


def tum_race(tum: Tum, pars: dict[str, Any]) -> Any:
    """Their Race from parsed parameters, deterministic, no VSE (as their race_handle builds it)."""
    return tum.race_cls(race_pars=pars["race_pars"], driver_pars=pars["driver_pars"],
                        car_pars=pars["car_pars"], tireset_pars=pars["tireset_pars"],
                        track_pars=pars["track_pars"], vse_pars=pars["vse_pars"], vse_paths=None,
                        use_prob_infl=False, create_rand_events=False,
                        monte_carlo_pars=pars["monte_carlo_pars"], event_pars=pars["event_pars"])


def tum_warm_up(tum: Tum, pars: dict[str, Any]) -> int:
    """Two races, checked valid and identical (NumPy warnings as errors); car-laps per race."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        first, second = tum_race(tum, pars), tum_race(tum, pars)
        first.simulate_race()
        second.simulate_race()
    if first.result_status != 0:
        raise SystemExit(f"TUM's race is not valid (result_status {first.result_status})")
    if not np.array_equal(first.racetimes, second.racetimes, equal_nan=True):
        raise SystemExit("TUM's race is not deterministic with these settings")
    return int(np.isfinite(first.laptimes[1:]).sum())


def _tum_batch(tum: Tum, pars: dict[str, Any], races: int) -> tuple[float, float]:
    """CPU s per race of one batch: (simulate_race only, Race construction + simulate_race)."""
    t0 = time.process_time()
    built = [tum_race(tum, pars) for _ in range(races)]
    t1 = time.process_time()
    for race in built:
        race.simulate_race()
    t2 = time.process_time()
    return (t2 - t1) / races, (t2 - t0) / races


def _ours_batch(scenario: Scenario, setup: Any, races: int, first_seed: int) -> float:
    """CPU s per race of one batch of racesim races, as benchmarks/race_throughput.py runs them
    (seeds of their own: a seed raced before would read its kept draws, racesim.seeding)."""
    t0 = time.process_time()
    for i in range(first_seed, first_seed + races):
        Race(setup, make_strategies(scenario), seed=i).run()
    return (time.process_time() - t0) / races


def _ours_side_by_side(scenario: Scenario, setup: Any, races: int, first_seed: int) -> tuple[float, int]:
    """CPU s per race of ``races`` racesim races run side by side, and their car-laps."""
    from racesim.batch import run_races

    t0 = time.process_time()
    logs = run_races([(setup, make_strategies(scenario), i) for i in range(first_seed, first_seed + races)])
    return (time.process_time() - t0) / races, sum(len(log.laps["car"]) for log in logs)


def spielberg_race(laps: int) -> tuple[str, Scenario]:
    """racesim at Spielberg over ``laps``: zeta in both cars, free air (what it is; the scenario)."""
    s = load_scenario(SPIELBERG)
    cars = tuple(dataclasses.replace(c, strategy="zeta") for c in s.cars)
    s = dataclasses.replace(s, cars=cars, race=dataclasses.replace(s.race, laps=laps, lap_model="free"))
    return f"Spielberg, {laps} laps: zeta on free air, 2 cars", s


def measure(scenario: Scenario, tum: Tum, pars: dict[str, Any], races: int,
            repeats: int, batch: int | None = None) -> tuple[float, float, float, float]:
    """µs per car-lap, best of ``repeats`` alternating batches: (racesim, TUM sim, TUM with
    build, racesim side by side in batches of ``batch``: nan without one)."""
    setup = prepare(scenario)
    ours_laps = len(Race(setup, make_strategies(scenario)).run().laps["car"])  # warm-up
    tum_laps = tum_warm_up(tum, pars)
    best_ours = best_sim = best_built = best_side = float("inf")
    for round_ in range(repeats):
        best_ours = min(best_ours, _ours_batch(scenario, setup, races, round_ * races))
        sim, built = _tum_batch(tum, pars, races)
        best_sim, best_built = min(best_sim, sim), min(best_built, built)
        if batch is not None:  # seeds of their own, after every sequential round's
            per_race, car_laps = _ours_side_by_side(scenario, setup, batch, 10_000_000 + round_ * batch)
            best_side = min(best_side, per_race * batch / car_laps)
    side = 1e6 * best_side if batch is not None else float("nan")
    return 1e6 * best_ours / ours_laps, 1e6 * best_sim / tum_laps, 1e6 * best_built / tum_laps, side


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tum", type=Path, required=True,
                    help=f"a checkout of TUM's race simulation ({CLONE_HINT})")
    ap.add_argument("--tum-commit", default=None,
                    help="the checkout's commit, to print when --tum is not a git clone")
    ap.add_argument("--tum-pars", default="pars_Spielberg_2019.ini",
                    help="TUM parameter file (racesim/input/parameters/), one without FCY phases or retirements")
    ap.add_argument("--races", type=int, default=50,
                    help="races per timed batch, each simulator (20-car races: a fifth)")
    ap.add_argument("--repeats", type=int, default=5, help="timed batches of each (best is reported)")
    ap.add_argument("--batch", type=int, default=None, metavar="N",
                    help="also time racesim's races N at a time side by side (20-car: N / 5)")
    args = ap.parse_args()
    if args.races < 1 or args.repeats < 1 or (args.batch is not None and args.batch < 1):
        ap.error("--races, --repeats and --batch must be >= 1")

    if not (args.tum / "racesim" / "src" / "race.py").is_file():
        print(f"TUM's race simulation not found at {args.tum}; get it with: {CLONE_HINT}", file=sys.stderr)
        raise SystemExit(2)
    tum = load_tum(args.tum.resolve())
    tum_by_key = tum_races(tum, args.tum_pars)
    shipped = load_scenario(SCENARIO)

    print(f"TUM: {tum.path}, commit {tum_commit(args.tum, args.tum_commit)}")
    print(f"TUM compatibility: {'; '.join(SHIMS)}")
    print(f"racesim: {SCENARIO.name}, {shipped.race.laps} laps; TUM: {args.tum_pars}, "
          f"{tum_by_key['full'][1]['race_pars']['tot_no_laps']} laps; NumPy {np.__version__}, "
          f"Python {sys.version.split()[0]}")
    print(f"CPU time, best of {args.repeats} alternating batches of {args.races} races "
          f"(20-car: {max(1, args.races // 5)}) each")
    ours_by_key = configurations(shipped)
    ours_by_key["spielberg"] = spielberg_race(int(tum_by_key["two"][1]["race_pars"]["tot_no_laps"]))
    width = max(len(what) for what, _ in ours_by_key.values())
    side_head = f" {'batched':>8} {'TUM/bat':>7}" if args.batch else ""
    print(f"{'configuration':<{width}} {'racesim':>8} {'TUM':>8} {'TUM/ours':>8} {'TUM+Race()':>10}{side_head}  TUM race")
    rows = {}
    tum_best: dict[str, tuple[float, float]] = {}
    for key, (_, scenario) in ours_by_key.items():
        _, pars = tum_by_key[TUM_FOR[key]]
        many = len(scenario.cars) > 2
        races = max(1, args.races // 5) if many else args.races
        batch = None if args.batch is None else (max(1, args.batch // 5) if many else args.batch)
        ours, tum_sim, tum_built, side = measure(scenario, tum, pars, races, args.repeats, batch)
        rows[key] = (ours, side, batch)
        # TUM's 2-driver race is timed beside several rows: one disturbed batch of it must not
        # make one row's ratio, so every row takes its best over the run
        sim, built = tum_best.get(TUM_FOR[key], (float("inf"), float("inf")))
        tum_best[TUM_FOR[key]] = (min(sim, tum_sim), min(built, tum_built))
    for key, (what, _) in ours_by_key.items():
        ours, side, batch = rows[key]
        tum_what = tum_by_key[TUM_FOR[key]][0]
        tum_sim, tum_built = tum_best[TUM_FOR[key]]
        side_cols = f" {side:8.2f} {tum_sim / side:7.1f}" if batch else ""
        print(f"{what:<{width}} {ours:8.2f} {tum_sim:8.2f} {tum_sim / ours:8.1f} {tum_built:10.2f}{side_cols}  {tum_what}")
    print("us per car-lap; TUM = simulate_race() only, best over every row that races the same TUM race; "
          "TUM+Race() = with the Race object's construction"
          + (f"; batched = racesim's races {args.batch} at a time side by side (20-car: {max(1, args.batch // 5)})"
             if args.batch else ""))


if __name__ == "__main__":
    main()

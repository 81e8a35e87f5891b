"""`racesim run` (one race of a scenario) and `racesim tournament` (strategies against each other)."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lapmodel.errors import InputError

if TYPE_CHECKING:
    from racesim.log import RaceLog
    from racesim.parallel import Executor
    from racesim.scenario import Scenario

RUN_OUTPUTS: tuple[str, ...] = ("laps.parquet", "events.parquet", "summary.json", "scenario.toml",
                                 "race.png", "*.rrd")
"""What a run may leave in its ``--out`` directory; a new run into it removes those it does not
write again (a recording of the old race would otherwise pass for one of the new)."""
TOURNAMENT_OUTPUTS: tuple[str, ...] = ("tournament.parquet", "races.parquet", "heatmap.png")

POST_RUN_RENDERERS: tuple[str, ...] = ("racesim.replay.plots:render_race_plot",)
"""``"module:function"`` hooks called after every ``racesim run`` as
``function(log, scenario) -> {file name: bytes}``; the run writes what they return into its
``--out`` (the race plot is one). They draw in a copy of the process where one can be made,
while the run records its replay."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add `run` and `tournament` to the racesim command line."""
    p = sub.add_parser(
        "run", help="run one race of a scenario file",
        description="Race the scenario's cars with their strategies in the race simulator, "
                    "write every lap and event as Parquet, a summary and a race plot into "
                    "--out, and print the classification and where each margin was made. "
                    "The same scenario and seed give the same files, byte for byte.")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", default=None,
                   help="output directory (laps.parquet, events.parquet, summary.json, race.png); a new run "
                        "into it removes the old run's outputs it does not write again (e.g. a .rrd); "
                        "default: out/<scenario name>, which a run of another scenario is not written over "
                        "without --force")
    p.add_argument("--force", action="store_true",
                   help="without --out: write over out/<scenario name> even if it holds another scenario's run")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--rrd", default=None, metavar="FILE.rrd",
                   help="also write a Rerun replay of the race (as `racesim replay DIR --save FILE`)")
    p.set_defaults(func=cmd_run)

    t = sub.add_parser(
        "tournament", help="every pair of strategies, both seats, many seeds",
        description="Race every pair of the file's [tournament] strategies in both starting "
                    "seats over many seeds, and print the win-rate matrix with Wilson 95 % "
                    "intervals; the races, the matrix and a heatmap go into --out.")
    t.add_argument("file", help="tournament scenario TOML file (with a [tournament] section)")
    t.add_argument("--races", type=int, default=None, help="races per pair (default: the file's)")
    t.add_argument("--workers", type=int, default=1, help="local worker processes")
    t.add_argument("--ray", action="store_true", help="run the races on Ray (a local instance)")
    t.add_argument("--ray-address", default=None, help="join a running Ray cluster at ADDR")
    t.add_argument("--out", required=True, help="output directory (tournament.parquet, races.parquet, heatmap.png)")
    t.add_argument("--json", action="store_true", help="print the result as JSON")
    t.add_argument("--seed", type=int, default=None, help="override the file's seed")
    t.set_defaults(func=cmd_tournament)


def cmd_run(args: argparse.Namespace) -> int:
    """Run the race, write its logs, print the summary."""
    from rich.console import Console

    from lapmodel.files import check_out_dir, remove_stale, write_bytes, write_text
    from racesim.commands.replay import rrd_path
    from racesim.race import run_race
    from racesim.race_setup import run_record
    from racesim.scenario import load_scenario, scenario_as_run
    from racesim.setup_cache import prepare_cached
    from racesim.verdict import explain

    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        if args.seed < 0:
            raise InputError(f"--seed: must be >= 0, got {args.seed}")
        scenario = scenario.with_seed(args.seed)
    out = check_out_dir(args.out if args.out is not None else _default_out(args.scenario, args.force))
    if args.rrd is not None:
        rrd_path(args.rrd, "--rrd")
    # The race itself takes milliseconds; loading (or, the first time, computing) the
    # frontier and ζ's table can take seconds, so show what is going on unless --json.
    console = Console(stderr=True, quiet=args.json)
    with _drawer() as drawer:  # imports the plotting while this process prepares and races
        with console.status("loading the frontier and ζ's table ..."):
            setup = prepare_cached(scenario)
        with console.status("racing ..."):
            log = run_race(setup)
        run = run_record(scenario, setup)
        files = log.write(out, run)
        files.append(write_text(scenario_as_run(args.scenario, scenario.race.seed), out / "scenario.toml"))
        rendered = drawer.map(render, [(POST_RUN_RENDERERS, log, scenario)])  # drawn meanwhile
        recording = None
        if args.rrd is not None:
            from racesim.replay.race_replay import save_race_recording

            with console.status("writing the replay ..."):
                recording = save_race_recording(out, args.rrd)
        files += [write_bytes(data, out / name) for name, data in next(rendered).items()]
    if recording is not None:
        files.append(recording)
    remove_stale(out, RUN_OUTPUTS, files)
    summary = {**log.summary(), "scenario": str(args.scenario), **run,
               "laps": scenario.race.laps, "files": [str(f) for f in files]}
    summary["why"] = explain(summary, log.lap_dicts(), setup.info.frontier.pit_loss_s)
    if args.json:
        from lapmodel.files import jsonable

        print(json.dumps(jsonable(summary), indent=2))
    else:
        _print_run(summary, log.capacities_kwh[0])
    return 0


def _default_out(scenario_path: str, force: bool) -> Path:
    """``out/<scenario name>``, said on stderr; refused when it holds another scenario's run.

    A run is this scenario's when its copy of the scenario is the one this run would write,
    bar the seed.

    Raises:
        InputError: it holds another scenario's run (or run outputs of unknown origin), and
            ``force`` is off.
    """
    from racesim.scenario import scenario_as_run

    out = Path("out") / Path(scenario_path).stem
    copy = out / "scenario.toml"
    if not force and out.is_dir():
        if copy.is_file():
            try:
                ours = scenario_as_run(scenario_path, 0) == scenario_as_run(copy, 0)
            except (OSError, UnicodeDecodeError):
                ours = False
        else:
            ours = not any((out / name).exists() for name in ("laps.parquet", "summary.json"))
        if not ours:
            raise InputError(f"{out}: holds the run of another scenario; pass --out DIR, or --force "
                             "to write over it")
    print(f"racesim: writing the run to {out} (no --out given)", file=sys.stderr)
    return out


def _drawer() -> Executor:
    """Where the post-run renderers draw: a copy of this process made now, which imports
    what they draw with while this one prepares, races and records the replay (they draw
    in memory, so an interrupted copy leaves no file); this process itself where no copy
    can be made (a fresh interpreter would take longer to start than the drawing)."""
    from racesim.parallel import InProcessExecutor, ProcessPoolExecutor, can_copy_this_process

    if not can_copy_this_process():
        return InProcessExecutor()
    pool = ProcessPoolExecutor(1, inherit=True)
    try:
        pool.start()
    except OSError:  # no process can be made (a limit on processes, or memory): draw here
        pool.abort()
        return InProcessExecutor()
    pool.map(import_renderers, [POST_RUN_RENDERERS])  # its first job; the drawing is its second
    return pool


def import_renderers(hooks: tuple[str, ...]) -> None:
    """Import the renderers' modules (matplotlib's, half a second)."""
    for hook in hooks:
        importlib.import_module(hook.partition(":")[0])


def render(job: tuple[tuple[str, ...], RaceLog, Scenario]) -> dict[str, bytes]:
    """Every renderer's files of one race, by name."""
    hooks, log, scenario = job
    files: dict[str, bytes] = {}
    for hook in hooks:
        module, _, name = hook.partition(":")
        files.update(getattr(importlib.import_module(module), name)(log, scenario))
    return files


def cmd_tournament(args: argparse.Namespace) -> int:
    """Play the tournament with a progress bar, write its outputs, print the matrix."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from lapmodel.files import check_out_dir, remove_stale
    from racesim.parallel import ProcessPoolExecutor, make_executor
    from racesim.scenario import load_scenario
    from racesim.tournament import (
        load_output_writers,
        plan,
        prepare_here,
        run_tournament,
        write_outputs,
    )

    scenario = load_scenario(args.file)
    if args.seed is not None:
        if args.seed < 0:
            raise InputError(f"--seed: must be >= 0, got {args.seed}")
        scenario = scenario.with_seed(args.seed)
    if scenario.tournament is None:
        raise InputError(f"{args.file}: tournament: missing section ([tournament] strategies = [...])")
    out = check_out_dir(args.out)
    races = args.races if args.races is not None else scenario.tournament.races
    total = sum(len(j.seeds) for j in plan(scenario, races))
    console = Console(stderr=True, quiet=args.json)
    with make_executor(args.workers, ray=args.ray, ray_address=args.ray_address, inherit=True) as ex:
        if isinstance(ex, ProcessPoolExecutor):  # workers copied from here: prepared, no start-up
            prepare_here(scenario)
            ex.start()  # before the progress bar's thread
        with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                      TimeRemainingColumn(), console=console, transient=args.json) as progress:
            task = progress.add_task("races", total=total)
            # with workers racing, this process imports what writes its outputs meanwhile
            result = run_tournament(scenario, races, ex, on_progress=lambda k: progress.advance(task, k),
                                    meanwhile=load_output_writers if ex.workers > 1 else None)
    files = write_outputs(result, out)
    remove_stale(out, TOURNAMENT_OUTPUTS, files)
    result.pop("outcomes")
    result.update({"races_per_pair": races, "workers": args.workers, "seed": scenario.race.seed,
                   "files": [str(f) for f in files]})
    if args.json:
        from lapmodel.files import jsonable

        print(json.dumps(jsonable(result), indent=2))
    else:
        _print_matrix(result)
    return 0


def _print_run(summary: dict[str, Any], capacity_kwh: float) -> None:
    from rich.console import Console

    from racesim.commands.replay import rerun_command
    from racesim.commands.tables import Column, clock, fit_table

    # A strategy's name is one word ("ppo:surrogate-zandvoort"): it goes, the last of the
    # columns that may, rather than break mid-word.
    columns = (Column("pos"), Column("car", "left"), Column("strategy", "left", drop=1, text=True),
               Column("race time"), Column("stops", drop=3), Column("charged\nkWh", drop=5),
               Column("final\nSoC", drop=4), Column("laps", drop=2))
    rows, notes = [], []
    for c in summary["cars"]:
        t = c["race_time_s"]
        if c["status"] != "finished":
            notes.append(f"{c['name']} retired: {c['reason']}")
        rows.append((str(c["position"]), c["name"], c["strategy"], "retired" if t is None else clock(t),
                     str(c["pit_stops"]), f"{c['energy_charged_kwh']:.1f}",
                     f"{100 * c['final_soc']:.0f} %", str(c["laps"])))
    console = Console()
    table, left_out = fit_table(columns, rows, console,
                                title=f"{summary['scenario']}: winner {summary['winner'] or 'none'}")
    console.print(table)
    if left_out:
        console.print(f"(left out to fit {console.width} columns: {', '.join(left_out)}; see summary.json)")
    for note in notes:
        console.print(note)
    for line in summary.get("why", []):
        console.print(line)
    files = [Path(f) for f in summary["files"]]
    console.print(f"logs: {', '.join(str(f) for f in files if f.suffix == '.parquet')} "
                  "(schema in docs/scenarios.md)")
    for f in files:
        if f.suffix == ".png":
            console.print(f"plot: {f}")
        elif f.suffix == ".rrd":
            console.print(f"replay: {f} (open it with `{rerun_command()} {f}`, or serve it in a browser "
                          f"with `racesim replay {f.parent} --serve`)")


def _print_matrix(result: dict[str, Any]) -> None:
    from rich.console import Console

    from racesim.commands.tables import Column, fit_table, percent_interval
    from strategies.registry import short_names

    names = result["strategies"]
    labels = short_names(names)
    columns = [Column("", "left", text=True)]
    columns += [Column(n, "center") for n in labels]
    columns.append(Column("2nd seat\nwins self"))
    rows = []
    for i, (a, label) in enumerate(zip(names, labels, strict=True)):
        cells = []
        for j in range(len(names)):
            r, ci = result["win_rate"][i][j], result["ci95"][i][j]
            cells.append("—" if i == j else percent_interval(r, ci, sep="\n"))
        s, ci = result["second_starter_win_rate"][a], result["second_starter_ci95"][a]
        rows.append((label, *cells, "—" if math.isnan(s) else percent_interval(s, ci, sep="\n")))
    console = Console()
    table, _ = fit_table(columns, rows, console, title=(
        f"win %, row beats column (Wilson 95 % interval below), {result['races_per_pair']} races per pair"))
    console.print(table)
    console.print(f"outputs: {', '.join(result['files'])}")

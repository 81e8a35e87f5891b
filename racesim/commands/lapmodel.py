"""`racesim lapmodel build-dataset | train-surrogate | validate`: the lap-to-lap transition.

``build-dataset`` samples boundary conditions and solves each as a Nash game (resumable: run
it again to continue); ``train-surrogate`` fits the MLP to a dataset; ``validate`` prints
the surrogate's held-out figures (``--json`` for machine-readable keys).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lapmodel.defaults import DEFAULT_TRACK, DEFAULT_VEHICLE
from lapmodel.errors import InputError
from lapmodel.files import check_out_dir, check_out_file

if TYPE_CHECKING:
    from lapmodel.surrogate.dataset import Design, NashSolve, Task
    from lapmodel.surrogate.model import Surrogate

SHIPPED_DATASET = "zandvoort_inmotion_{method}.parquet"
"""A shipped dataset in ``lapmodel/data/datasets/``, by its method (the one a shipped surrogate
of that method was trained on)."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``lapmodel`` group to the racesim command line."""
    p = sub.add_parser("lapmodel", help="the lap-to-lap transition: two-car lap dataset, surrogate",
                       description="Build the dataset of two-car lap games, fit the surrogate "
                                   "that the race uses between laps, and check it on held-out games.")
    lsub = p.add_subparsers(dest="lapmodel_command", metavar="SUBCOMMAND", required=True)

    b = lsub.add_parser("build-dataset", help="solve sampled two-car laps as games (resumable)",
                        description="Sample boundary conditions (gap, both budgets), solve each "
                                    "two-car lap, and write the rows, failures included, into one "
                                    "Parquet file; an interrupted build resumes from its parts.")
    b.add_argument("--samples", type=_integer, required=True, help=f"training-design samples (1..{MAX_SAMPLES})")
    b.add_argument("--test-samples", type=_integer, default=None,
                   help=f"samples of the independent test design (default: a third of --samples; "
                        f"at most {MAX_SAMPLES})")
    b.add_argument("--repeats", type=int, default=None,
                   help="training samples solved again from other warm starts (default: 1 in 20)")
    b.add_argument("--workers", type=int, default=1, help="parallel solves")
    b.add_argument("--ray", action="store_true", help="run the solves on Ray (a local instance)")
    b.add_argument("--ray-address", default=None, help="join a running Ray cluster at ADDR")
    b.add_argument("--seed", type=int, default=0, help="seed of the sampling designs")
    b.add_argument("--ds", type=float, default=20.0, help="grid step of the game, m (default 20)")
    b.add_argument("--method", default="ibr",
                   help="ibr: each sample is the two-car Nash game (iterated best response, verified); "
                        "follower: the follower's best response to the leader's single-car lap "
                        "(lapmodel/nash/follower.py; no equilibrium, used where the game does not settle); "
                        "stackelberg: the leader-follower lap (the car ahead commits, the car behind answers; "
                        "lapmodel/nash/lap_stackelberg.py, certified; rows add the leader, order_change and "
                        "the certificate)")
    b.add_argument("--gap-band", default=None, metavar="LO,HI",
                   help="the design's gaps at the line, s (default 0.15,2.5); beyond HI a lap is free air")
    b.add_argument("--dt-band", default=None, metavar="LO,HI",
                   help="the design's band of free-air lap-time differences follower minus leader, s "
                        "(default -4,3: the follower dataset's)")
    b.add_argument("--gap-power", type=float, default=None,
                   help="gaps are lo + (hi - lo) u^P: above 1, more samples close up (default 1.5)")
    b.add_argument("--focus", type=float, default=None, metavar="SHARE",
                   help="share of samples drawn from the design's focus box, where the race's interacting "
                        "laps lie (gaps 0.15-1 s, leaders 5-8 %%, followers -1..+5 s slower in free air; "
                        "default 0)")
    b.add_argument("--extend-dt-band", default=None, metavar="LO,HI",
                   help="a further band of free-air differences beside --dt-band, sampled apart with its own "
                        "sample ids (an existing build may gain one; its solves go first); the surrogate's "
                        "domain then spans both bands")
    b.add_argument("--extend-samples", type=_integer, default=0,
                   help="training samples of the extension (default 0)")
    b.add_argument("--extend-test-samples", type=_integer, default=None,
                   help="test samples of the extension (default: a third of --extend-samples)")
    b.add_argument("--track", default=DEFAULT_TRACK, help=f"circuit name or path to its TOML (default {DEFAULT_TRACK})")
    b.add_argument("--vehicle", default=DEFAULT_VEHICLE, help=f"car name or path to its TOML (default {DEFAULT_VEHICLE})")
    b.add_argument("--chunk-size", type=int, default=4,
                   help="solves per chunk file (a kill loses at most these, less one, and the solves running)")
    b.add_argument("--proximal", type=float, default=None,
                   help=f"proximal weight of the best responses, a number in [0, {MAX_PROXIMAL:g}] "
                        "(default: the lap game's)")
    b.add_argument("--max-iter", type=int, default=None,
                   help=f"IPOPT iteration limit of each solve, 1..{MAX_ITER} (default: the lap game's max_iter); a "
                        "start that will fail otherwise burns the whole limit before saying so")
    b.add_argument("--retry-failed", action="store_true", help="solve again the samples whose solve failed")
    b.add_argument("--complete-delay-parts", action="store_true",
                   help="Stackelberg rows built before the leader's delay parts were kept: fill them in where "
                        "they follow from the row (its leader committed to its single-car lap; a single-car "
                        "solve gives the slope), and solve again the others")
    b.add_argument("--max-solves", type=int, default=None,
                   help="stop after this many solves and merge (0: only merge what is done)")
    b.add_argument("--split", choices=("train", "test", "repeats"), default=None,
                   help="solve only this split's pending samples this run (train: the training design "
                        "and its repeats; repeats: only the repeats, the first --repeats training samples "
                        "solved again from moved starts); the design and the file are the whole build's")
    b.add_argument("--out", required=True, help="dataset Parquet file")
    b.set_defaults(func=cmd_build)

    t = lsub.add_parser("train-surrogate", help="fit the surrogate MLP to a dataset",
                        description="Fit the surrogate to a dataset's solved rows and write its weights "
                                    "with a sidecar of its scaler and provenance: one MLP of the lap's "
                                    "residuals, or for a Stackelberg dataset two parts, a classifier of "
                                    "the order at the line and a residual branch per order.")
    t.add_argument("--dataset", default=None, help="dataset Parquet file (default: the shipped one)")
    t.add_argument("--out", required=True, help="weights stem: writes STEM.safetensors and STEM.json")
    t.add_argument("--epochs", type=int, default=TrainDefault("epochs"), help="full passes over the training rows")
    t.add_argument("--hidden", default=TrainDefault("hidden"), help="hidden layer widths, comma-separated")
    t.add_argument("--gp-points", dest="gp_points", type=int, default=TrainDefault("gp_points"),
                   help="points over the domain where a two-part regressor's branches also follow the "
                        "Gaussian process of their rows (0: the rows alone)")
    t.add_argument("--seed", type=int, default=TrainDefault("seed"),
                   help="seed of the initial weights and the shuffles")
    t.add_argument("--parts", type=int, choices=(1, 2), default=None,
                   help="1: one MLP of the residuals; 2: an order classifier and a residual branch per order "
                        "(default: 2 for a Stackelberg dataset, else 1)")
    t.add_argument("--json", action="store_true", help="print the training report as JSON")
    t.set_defaults(func=cmd_train)

    d = lsub.add_parser("show-dataset", help="counts by status and split, solve times, a status map",
                        description="Summarise a dataset: rows by status and split, solve times, "
                                    "and optionally a map of where solves succeeded and failed.")
    d.add_argument("--dataset", default=None, help="dataset Parquet file (default: the shipped one)")
    d.add_argument("--plot", default=None, help="PNG of where solves succeeded and failed")
    d.set_defaults(func=cmd_show)

    v = lsub.add_parser("validate", help="held-out figures of a surrogate against its dataset",
                        description="Compare a surrogate's predictions with the exact games of its "
                                    "dataset's test split: errors of the gap and of the energies.")
    v.add_argument("--dataset", default=None, help="dataset Parquet file (default: the shipped one)")
    v.add_argument("--weights", default=None, help="weights stem or file (default: the shipped surrogate)")
    v.add_argument("--json", action="store_true", help="print one JSON object")
    v.add_argument("--plots", default=None, help="directory for predicted-vs-exact PNGs")
    v.set_defaults(func=cmd_validate)


MAX_SAMPLES = 100_000
"""Most samples of one design (``--samples``, ``--test-samples``): a solve takes seconds to
minutes, so 100 000 is already weeks of solving; a larger count is a typo."""
MAX_PROXIMAL = 1e6
"""Largest ``--proximal`` weight: far above it every best response stays at its start."""
MAX_ITER = 100_000
"""Largest ``--max-iter``: IPOPT's own default is 3000."""


def _integer(text: str) -> int | str:
    """An integer as typed, also in exponent form ("1e5"); anything else is kept as text so
    that :func:`_count` names the option in its one-line error."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() else text


@dataclass(frozen=True)
class TrainDefault:
    """A flag's default that :class:`lapmodel.surrogate.train.TrainConfig` owns.

    It is read from there only when ``--help`` shows it or the command runs, so building the
    command line does not import the training module (and pyarrow).
    """

    field: str

    def value(self) -> Any:
        """TrainConfig's default of the field."""
        from lapmodel.surrogate.train import TrainConfig

        return getattr(TrainConfig, self.field)

    def __str__(self) -> str:
        v = self.value()
        return ",".join(str(x) for x in v) if isinstance(v, tuple) else str(v)


def train_config(args: argparse.Namespace) -> Any:
    """The :class:`~lapmodel.surrogate.train.TrainConfig` of ``train-surrogate``'s flags: the
    flags given, TrainConfig's defaults for the rest.

    Raises:
        InputError: ``--hidden`` or ``--epochs`` out of range.
    """
    from lapmodel.surrogate.train import TrainConfig

    given = {name: getattr(args, name) for name in ("epochs", "hidden", "seed", "gp_points")
             if not isinstance(getattr(args, name), TrainDefault)}
    if "hidden" in given:
        text = given["hidden"]
        try:
            given["hidden"] = tuple(int(h) for h in text.split(","))
        except ValueError:
            raise InputError(f"--hidden: must be comma-separated integers, got {text!r}") from None
        if not given["hidden"] or min(given["hidden"]) < 1:
            raise InputError(f"--hidden: widths must be >= 1, got {text!r}")
    if "epochs" in given:
        _count(given["epochs"], "--epochs", 1)
    if "gp_points" in given:
        _count(given["gp_points"], "--gp-points", 0, 100_000)
    return TrainConfig(**given)


def _count(value: int | str, flag: str, minimum: int = 0, maximum: int | None = None) -> int:
    if isinstance(value, str):
        raise InputError(f"{flag}: must be an integer, got {value!r}")
    if value < minimum or (maximum is not None and value > maximum):
        bound = f">= {minimum}" if maximum is None else f"in {minimum}..{maximum}"
        raise InputError(f"{flag}: must be an integer {bound}, got {value}")
    return value


def dataset_path(given: str | None = None, method: str | None = None) -> Path:
    """The dataset file ``given`` (a ``--dataset`` argument), else the shipped one of
    ``method`` (``lapmodel/data/datasets/``; by default that of the surrogate the race uses)."""
    from importlib import resources

    from lapmodel.surrogate.model import SHIPPED_METHOD

    if given:
        return Path(given)
    name = SHIPPED_DATASET.format(method=method or SHIPPED_METHOD)
    return Path(str(resources.files("lapmodel"))) / "data" / "datasets" / name


_SOLVES = {"ibr": "Nash solves", "follower": "follower responses", "stackelberg": "Stackelberg solves"}
"""The methods a build takes, and the progress bar's name of their solves."""


def cmd_build(args: argparse.Namespace) -> int:
    """Build (or continue) a dataset with a progress bar; print what was done."""
    from collections import Counter

    from lapmodel.surrogate.dataset import unsplit
    from lapmodel.surrogate.store import build_dataset, pending, read_rows
    from racesim.parallel import make_executor

    out = check_out_file(args.out)
    parts = out.with_name(out.name + ".parts")  # where the chunks go, beside out
    if parts.exists() and not parts.is_dir():
        raise InputError(f"--out: {parts} is a file; a build keeps its chunks in a directory of that name")
    tasks, solve, meta = _build_plan(args)
    if args.split == "repeats":  # the same design and meta: the spread of its solves, measured first
        tasks = [t for t in tasks if t.repeat > 0]
    elif args.split is not None:  # the same design and meta: the other split's rows stay as they are
        tasks = [t for t in tasks if t.split == args.split]
    redo = None
    if args.complete_delay_parts:
        if args.method != "stackelberg":
            raise InputError(f"--complete-delay-parts: only a Stackelberg build has them, not --method {args.method}")
        _fill_delay_parts(out, meta)
        redo = unsplit
    todo = pending(out, tasks, meta, args.retry_failed, redo)
    if args.max_solves is not None:
        todo = todo[:_count(args.max_solves, "--max-solves")]
    with make_executor(args.workers, ray=args.ray, ray_address=args.ray_address) as ex, \
            _progress(len(todo), _SOLVES[args.method]) as on_row:
        report = build_dataset(out, tasks, solve, ex.as_completed, meta=meta, chunk_size=args.chunk_size,
                               on_row=on_row, retry_failed=args.retry_failed, max_solves=args.max_solves,
                               redo=redo)
    table, _ = read_rows(report.path)
    statuses = dict(sorted(Counter(table["status"].to_pylist()).items()))
    print(json.dumps({"out": str(report.path), "rows": report.total, "solved_now": report.solved_now,
                      "already_done": report.already_done, "failed": report.failed, "statuses": statuses}))
    return 0


def _build_plan(args: argparse.Namespace) -> tuple[list[Task], NashSolve, dict[str, Any]]:
    """(tasks, solve, meta) of a build from the command's arguments (checked)."""
    from lapmodel.frontier import load_frontier
    from lapmodel.surrogate.dataset import (
        EXTENSION_ID_OFFSET,
        NashSolve,
        dataset_physics_hash,
        extension_design,
        make_tasks,
    )
    from lapmodel.track.circuit import load_track
    from lapmodel.track.lookup import is_track_file
    from lapmodel.vehicle import load_vehicle

    n = _count(args.samples, "--samples", 1, MAX_SAMPLES)
    n_test = _count(args.test_samples if args.test_samples is not None else max(1, n // 3), "--test-samples",
                    0, MAX_SAMPLES)
    n_rep = _count(args.repeats if args.repeats is not None else max(1, n // 20), "--repeats", 0, n)
    _count(args.seed, "--seed", 0, 2**63 - 1)
    _count(args.chunk_size, "--chunk-size", 1, MAX_SAMPLES)
    if args.proximal is not None and not 0.0 <= args.proximal <= MAX_PROXIMAL:  # NaN fails too
        raise InputError(f"--proximal: must be a number in [0, {MAX_PROXIMAL:g}], got {args.proximal}")
    if not (math.isfinite(args.ds) and args.ds > 0):
        raise InputError(f"--ds: must be a positive number of metres, got {args.ds}")
    track = load_track(args.track, args.ds)
    vehicle = load_vehicle(args.vehicle)
    design = _design_of(args)
    # the design's free-air band comes from the frontier on the game's own grid
    frontier = load_frontier(track, vehicle, args.ds)
    tasks = make_tasks(design, frontier.lap_times_at, n, n_test, n_rep, args.seed)
    extension: dict[str, Any] | None = None
    if args.extend_dt_band is not None:
        ext = extension_design(design, _band(args.extend_dt_band, "--extend-dt-band"), frontier.lap_times_at)
        n_ext = _count(args.extend_samples, "--extend-samples", 0, MAX_SAMPLES)
        n_ext_test = _count(args.extend_test_samples if args.extend_test_samples is not None else n_ext // 3,
                            "--extend-test-samples", 0, MAX_SAMPLES)
        if n_ext + n_ext_test == 0:
            raise InputError("--extend-samples: an extension needs samples, got 0 and 0 test samples")
        # its own Sobol stream, and first: a band added to a build is what the next solves are for
        tasks = make_tasks(ext, frontier.lap_times_at, n_ext, n_ext_test, 0, [args.seed, 1],
                           id_offset=EXTENSION_ID_OFFSET) + tasks
        extension = {"design": _design_dict(ext), "samples": n_ext, "test_samples": n_ext_test}
    elif args.extend_samples or args.extend_test_samples:
        raise InputError("--extend-samples: give the extension's band too (--extend-dt-band LO,HI)")
    overrides: tuple[tuple[str, float], ...] = (
        () if args.proximal is None else (("proximal", float(args.proximal)),))
    if args.max_iter is not None:
        _count(args.max_iter, "--max-iter", 1, MAX_ITER)
        overrides += (("max_iter", int(args.max_iter)),)
    if args.method not in _SOLVES:
        raise InputError(f"--method: must be 'ibr', 'follower' or 'stackelberg', got {args.method!r}")
    if args.method == "stackelberg" and args.proximal is not None:
        raise InputError("--proximal: a setting of the Nash game's best responses; stackelberg has none")
    # a circuit given by path is recorded by its absolute path, so the dataset's later checks
    # (train-surrogate, validate, a race) load the same file from any directory
    track_arg = str(Path(args.track).resolve()) if is_track_file(args.track) else track.id
    solve = NashSolve(track_arg, args.vehicle, float(args.ds), args.method, overrides)
    build: dict[str, Any] = {"design": _design_dict(design), "seed": args.seed, "ds": float(args.ds),
                             "track": track_arg, "vehicle": vehicle.name, "method": args.method,
                             "nash_overrides": dict(overrides)}
    if extension is not None:
        build["extension"] = extension
    meta = {"physics_hash": dataset_physics_hash(track_arg, args.vehicle, args.ds, args.method), "build": build}
    return tasks, solve, meta


def _design_of(args: argparse.Namespace) -> Design:
    """The sampling design: :class:`Design`'s defaults, with ``--gap-band``, ``--dt-band``,
    ``--gap-power`` and ``--focus``."""
    from lapmodel.surrogate.dataset import Design

    changes: dict[str, Any] = {}
    for flag, value, field in (("--gap-band", args.gap_band, "gap_s"), ("--dt-band", args.dt_band, "dt_free_s")):
        if value is None:
            continue
        lo, hi = _band(value, flag)
        if field == "gap_s" and not lo > 0:
            raise InputError(f"{flag}: LO must be above 0 (a car behind on the same line), got {value!r}")
        changes[field] = (lo, hi)
    if args.gap_power is not None:
        if not (math.isfinite(args.gap_power) and 0.2 <= args.gap_power <= 5.0):
            raise InputError(f"--gap-power: must be a number in [0.2, 5], got {args.gap_power}")
        changes["gap_power"] = float(args.gap_power)
    if args.focus is not None:
        if not 0.0 <= args.focus <= 1.0:  # NaN fails too
            raise InputError(f"--focus: must be a share in [0, 1], got {args.focus}")
        changes["focus_share"] = float(args.focus)
    return Design(**changes)


@contextlib.contextmanager
def _progress(total: int, what: str = "Nash solves") -> Iterator[Callable[[dict], None]]:
    """A rich progress bar with an ETA over this run's solves; yields the per-row callback.

    Off a terminal (a nohup log) it also prints one plain line per solve.
    """
    from rich import progress as rp

    columns = (rp.TextColumn("{task.description}"), rp.BarColumn(), rp.MofNCompleteColumn(),
               rp.TextColumn("{task.fields[fails]} failed"), rp.TimeElapsedColumn(), rp.TimeRemainingColumn())
    with rp.Progress(*columns) as progress:
        bar = progress.add_task(what, total=total, fails=0)
        fails = [0]

        def on_row(row: dict) -> None:
            fails[0] += row["status"] != "solved"
            progress.update(bar, advance=1, fails=fails[0])
            if not progress.console.is_terminal:
                task = progress.tasks[0]
                # rich's own estimate looks at the last 30 s only, and solves take minutes
                done = max(task.completed, 1.0)
                eta = (task.elapsed or 0.0) / done * (total - task.completed)
                print(f"[{int(task.completed)}/{total}] id {row['sample_id']} repeat {row['repeat']} "
                      f"{row['status']} {row['solve_time_s']:.0f} s, eta {eta:.0f} s", flush=True)

        yield on_row


def _band(value: str, flag: str) -> tuple[float, float]:
    """``LO,HI`` of a band option, checked."""
    try:
        lo, hi = (float(v) for v in str(value).split(","))
    except ValueError:
        raise InputError(f"{flag}: expected LO,HI in seconds, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise InputError(f"{flag}: need finite LO < HI, got {value!r}")
    return lo, hi


def _design_dict(design: Design) -> dict:
    from dataclasses import asdict

    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(design).items()}


def _fill_delay_parts(out: Path, meta: dict[str, Any]) -> None:
    """Fill in the delay parts of ``out``'s rows that follow from the row, and say how many."""
    import sys
    from functools import cache

    import pyarrow as pa

    from lapmodel.surrogate.dataset import single_car_slope, split_single_car_row, splittable
    from lapmodel.surrogate.store import read_rows, replace_rows

    if not out.is_file():
        return
    table, found = read_rows(out)
    rows = table.to_pylist()
    if not any(splittable(r) for r in rows):
        return
    build = found.get("build", {})
    slope = cache(single_car_slope(build.get("track") or DEFAULT_TRACK, build.get("vehicle") or DEFAULT_VEHICLE,
                                   float(build.get("ds", 20.0))))   # a sample's repeats share its budget
    filled = [split_single_car_row(r, slope) for r in rows]
    new = [r if f is None else f for f, r in zip(filled, rows, strict=True)]
    replace_rows(out, pa.Table.from_pylist(new, schema=table.schema), meta)
    print(f"racesim: {out}: the leader's delay parts filled in for {sum(f is not None for f in filled)} rows "
          "(single-car commitments)", file=sys.stderr)


def cmd_train(args: argparse.Namespace) -> int:
    """Train on a dataset and write the weights and sidecar."""
    from lapmodel.frontier import load_frontier
    from lapmodel.surrogate.dataset import build_domain, race_rows
    from lapmodel.surrogate.model import surrogate_to_files
    from lapmodel.surrogate.store import check_rows_match_build, read_rows
    from lapmodel.surrogate.train import train_surrogate, train_two_part

    config = train_config(args)
    stem = _named_stem(args.out)
    for suffix in (".safetensors", ".json"):
        check_out_file(stem.with_name(stem.name + suffix), "--out")
    path = dataset_path(args.dataset)
    table, meta = read_rows(path)
    check_rows_match_build(table, meta, str(path))
    table, unsplit = race_rows(table)  # a committed leader's lap on its physical delay
    build = meta.get("build", {})
    domain = build_domain(build)
    if set(domain) < {"gap_s", "leader_energy", "follower_energy", "dt_free_s"}:
        raise InputError(f"{path}: build.design: missing the domain, got {sorted(domain)}")
    provenance = {"track": build.get("track"), "vehicle": build.get("vehicle"), "ds": build.get("ds"),
                  "method": build.get("method", "ibr"),
                  "dataset_physics_hash": meta.get("physics_hash"), "dataset": path.name}
    # the race's free-air frontier: the monotonicity penalty is on the gap change it predicts
    frontier = load_frontier(build.get("track") or DEFAULT_TRACK, build.get("vehicle") or DEFAULT_VEHICLE)
    # the Stackelberg lap's outcome jumps where the follower passes: a classifier places the
    # jump, a smooth branch per order fits each side (lapmodel/surrogate/model.py)
    parts = args.parts or (2 if provenance["method"] == "stackelberg" else 1)
    fit = train_two_part if parts == 2 else train_surrogate
    surrogate, report = fit(table, domain, config, provenance, lap_time=frontier.lap_times_at)
    files = surrogate_to_files(surrogate, stem)
    report = {**report, "rows_without_delay_parts": unsplit, "files": [str(f) for f in files]}
    print(json.dumps(report, indent=None if args.json else 1))
    return 0


def _named_stem(value: str) -> Path:
    """``--out STEM`` of the weights (a given .json or .safetensors suffix is dropped)."""
    if not value.strip():
        raise InputError("--out: empty path; name where to write")
    p = Path(value)
    return p.with_suffix("") if p.suffix in (".json", ".safetensors") else p


def cmd_show(args: argparse.Namespace) -> int:
    """Print one JSON object describing a dataset (and plot its status map)."""
    from collections import Counter

    import numpy as np

    from lapmodel.surrogate.dataset import race_row
    from lapmodel.surrogate.store import read_rows

    plot = check_out_file(args.plot, "--plot") if args.plot is not None else None
    path = dataset_path(args.dataset)
    table, meta = read_rows(path)
    cols = table.to_pydict()
    times = np.asarray(cols["solve_time_s"], float)
    solved = np.asarray([s == "solved" for s in cols["status"]])
    out = {"dataset": str(path), "rows": table.num_rows, "physics_hash": meta.get("physics_hash"),
           "build": meta.get("build"),
           "statuses": dict(sorted(Counter(cols["status"]).items())),
           "by_split": {f"{sp}/{st}": n for (sp, st), n in sorted(Counter(zip(cols["split"], cols["status"],
                                                                                strict=True)).items())},
           "solve_time_s": {"solved_median": float(np.median(times[solved])) if solved.any() else None,
                            "failed_median": float(np.median(times[~solved])) if (~solved).any() else None,
                            "total": float(times.sum()),
                            "mean": float(times.mean()) if len(times) else None}}
    if "extension" in (meta.get("build") or {}):  # the rows of the band added to the design
        from lapmodel.surrogate.dataset import EXTENSION_ID_OFFSET

        added = [i for i, sid in enumerate(cols["sample_id"]) if sid >= EXTENSION_ID_OFFSET]
        out["extension_by_split"] = {f"{sp}/{st}": n for (sp, st), n in sorted(Counter(
            (cols["split"][i], cols["status"][i]) for i in added).items())}
    if "solve_cpu_s" in cols:  # a Stackelberg dataset: CPU time too, where its rows have it
        cpu = np.asarray([np.nan if c is None else c for c in cols["solve_cpu_s"]], float)
        known = np.isfinite(cpu)
        out["solve_cpu_s"] = {"rows": int(known.sum()), "total": float(cpu[known].sum()),
                              "mean": float(cpu[known].mean()) if known.any() else None,
                              "wall_of_those_rows": float(times[known].sum())}
    if "order_change" in cols:  # a Stackelberg dataset: how often the order changed, the search's rounds
        done = [i for i, st in enumerate(cols["status"]) if st == "solved"]
        rounds = [cols["rounds"][i] for i in done]
        out["order_change"] = sum(bool(cols["order_change"][i]) for i in done)
        out["rounds"] = {"median": float(np.median(rounds)), "max": int(max(rounds))} if rounds else None
        # solved rows the race cannot take yet (build-dataset ... --complete-delay-parts gives them)
        out["rows_without_delay_parts"] = sum(race_row(r) is None for r in table.to_pylist())
    if plot is not None:
        from lapmodel.surrogate.plots import write_dataset_map

        out["plot"] = str(write_dataset_map(table, plot))
    print(json.dumps(out, indent=1))
    return 0


def cmd_validate(args: argparse.Namespace) -> int:
    """Held-out figures of the surrogate on its dataset's test design."""
    from lapmodel.surrogate.check import target_checks, validation_report
    from lapmodel.surrogate.dataset import race_rows
    from lapmodel.surrogate.model import load_surrogate
    from lapmodel.surrogate.store import check_rows_match_build, read_rows

    plots = check_out_dir(args.plots, "--plots") if args.plots is not None else None
    surrogate = load_surrogate(args.weights)
    path = dataset_path(args.dataset, surrogate.meta.get("method"))
    table, meta = read_rows(path)
    check_rows_match_build(table, meta, str(path))  # as train-surrogate checks it
    d_method, s_method = meta.get("build", {}).get("method", "ibr"), surrogate.meta.get("method", "ibr")
    if d_method != s_method:
        raise InputError(f"{path}: build.method: the dataset holds {d_method!r} laps, the surrogate was "
                         f"trained on {s_method!r} laps; pass the dataset it was trained on (--dataset)")
    if meta.get("physics_hash") != surrogate.meta.get("dataset_physics_hash"):
        raise InputError(f"{path}: physics_hash: the surrogate was trained on another dataset "
                         f"({str(surrogate.meta.get('dataset_physics_hash'))[:12]} vs {str(meta.get('physics_hash'))[:12]})")
    table, unsplit = race_rows(table)  # as train-surrogate takes the rows
    report: dict[str, Any] = dict(validation_report(surrogate, table))
    if "extension" in meta.get("build", {}):  # the figures over the test rows of the added band alone
        from lapmodel.surrogate.dataset import extension_rows

        band = validation_report(surrogate, extension_rows(table))
        report["extension"] = {k: band[k] for k in ("n_test", "n_test_order_change", "order_accuracy",
                                                   "order_balanced_accuracy", "heldout_rmse_gap_given_order_s",
                                                   "heldout_mae_lap_time_s") if k in band}
    if unsplit:
        report["rows_without_delay_parts"] = unsplit
    report["monotone_violations"] = _monotone(surrogate)
    if plots is not None:
        from lapmodel.surrogate.plots import write_validation_plots

        report["plots"] = [str(p) for p in write_validation_plots(surrogate, table, plots)]
    report["targets"] = target_checks(report)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        print(_validation_table(report))
    return 0


def _validation_table(report: dict[str, Any]) -> str:
    """The report as rows of key, value and, where the key has one, its target and whether it is met."""
    targets = report["targets"]
    rows: list[tuple[str, str, str]] = []
    for key, value in report.items():
        if key == "targets":
            continue
        if isinstance(value, dict):  # the extension's figures, indented under their name
            rows.append((key, "", ""))
            rows.extend((f"  {k}", _figure(v), "") for k, v in value.items())
            continue
        t = targets.get(key)
        aim = "" if t is None else f"{t['sense']} {_figure(t['bound'])}: {'met' if t['met'] else 'NOT MET'}"
        rows.append((key, _figure(value), aim))
    width = max(len(k) for k, _, _ in rows)
    vwidth = max(len(v) for _, v, _ in rows)
    return "\n".join(f"{k:{width}s}  {v:>{vwidth}s}  {a}".rstrip() for k, v, a in rows)


def _figure(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    return str(value)


def _monotone(surrogate: Surrogate) -> int:
    """Raw violations on a dense (gap, leader budget) grid, each with the full budget sweep."""
    import numpy as np

    from lapmodel.frontier import load_frontier
    from lapmodel.surrogate.check import monotone_violations
    from lapmodel.transition import SurrogateLapModel

    meta = surrogate.meta
    model = SurrogateLapModel(load_frontier(meta.get("track") or DEFAULT_TRACK, meta.get("vehicle") or DEFAULT_VEHICLE),
                              surrogate, candidates=401)

    gaps = np.linspace(surrogate.x_lo[0], surrogate.x_hi[0], 25)
    leads = np.linspace(surrogate.x_lo[1], surrogate.x_hi[1], 25)
    return monotone_violations(model.gap_changes, gaps, leads)

"""What the research scripts of experiments/ share: the lap-case arguments, one error rule and
the reading of their resumable JSON-lines results.

Run a script from the repository root as a module, e.g. ``python -m experiments.nash_sweep
--help``. :func:`run` gives every script the command line's rule: bad input is one line
and exit status 2, a failed solve one line and exit status 1, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from lapmodel.errors import InputError, RacesimError, SolveError

if TYPE_CHECKING:
    from lapmodel.nash.lap_game import GameParams
    from lapmodel.vehicle import VehicleParams


def run(prog: str, main: Callable[[Sequence[str] | None], int]) -> NoReturn:
    """Exit with ``main()``'s status, turning racesim's errors into one line on stderr."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # one solve per core; set before casadi loads
    from lapmodel.interrupts import interrupt_signal, stop_on_signals

    try:
        with stop_on_signals():  # SIGTERM too ends the script's worker pools, as Ctrl-C does
            try:
                status = main(None)
            except KeyboardInterrupt:
                print(f"{prog}: interrupted", file=sys.stderr)
                status = 128 + int(interrupt_signal() or 2)  # 130 for Ctrl-C, 143 for SIGTERM
    except InputError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        status = 2
    except SolveError as exc:
        print(f"{prog}: solve failed: {exc} (status {exc.status})", file=sys.stderr)
        status = 1
    except RacesimError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        status = 1
    except KeyboardInterrupt:  # one that came while signals were not yet (or no longer) watched
        print(f"{prog}: interrupted", file=sys.stderr)
        status = 130
    sys.exit(status)


def _pairs(items: list[str], where: str) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError(f"{where}: expected KEY=VALUE, got {item!r}")
        out[key] = value
    return out


def _typed(template: object, values: dict[str, str], where: str) -> dict[str, object]:
    """Convert strings to the types of the dataclass fields of ``template``."""
    kinds = {f.name: type(getattr(template, f.name)) for f in dataclasses.fields(template)}
    out: dict[str, object] = {}
    for key, text in values.items():
        if key not in kinds:
            raise InputError(f"{where}: {key}: unknown (known: {sorted(kinds)})")
        kind = kinds[key]
        if kind is bool:
            out[key] = text.lower() in ("1", "true", "yes")
        else:
            try:
                out[key] = kind(text)
            except ValueError:
                raise InputError(f"{where}: {key}: not a {kind.__name__}: {text!r}") from None
    return out


def case_parser(description: str | None) -> argparse.ArgumentParser:
    """The arguments of one lap case: the gap, both budgets, ds and the replaced constants."""
    ap = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gap", type=float, required=True, help="t_B - t_A at the line, s")
    ap.add_argument("--energy-a", type=float, required=True, help="car A's budget, fraction")
    ap.add_argument("--energy-b", type=float, required=True, help="car B's budget, fraction")
    ap.add_argument("--ds", type=float, default=20.0, help="grid step, m (default 20)")
    ap.add_argument("--game", action="append", default=[], metavar="KEY=VALUE",
                    help="replace a game.toml constant (repeatable)")
    ap.add_argument("--aero", action="append", default=[], metavar="KEY=VALUE",
                    help="replace an [aero_interaction] constant of the car (repeatable)")
    return ap


def case_physics(args: argparse.Namespace) -> tuple[dict[str, object], dict[str, object], GameParams, VehicleParams]:
    """(game overrides, aero overrides, GameParams, vehicle) with ``--game``/``--aero`` applied."""
    from lapmodel.aero import InteractionParams
    from lapmodel.nash.lap_game import load_game_params
    from lapmodel.vehicle import load_vehicle

    game_over = _typed(load_game_params(), _pairs(args.game, "--game"), "--game")
    aero_over = _typed(InteractionParams(), _pairs(args.aero, "--aero"), "--aero")
    params = dataclasses.replace(load_game_params(), **game_over)
    vehicle = load_vehicle("inmotion")
    vehicle = dataclasses.replace(vehicle, aero_interaction={**vehicle.aero_interaction, **aero_over})
    return game_over, aero_over, params, vehicle


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a results file (none if it does not exist yet).

    Raises:
        InputError: a line that is not a JSON row (one cut off by an interrupt, say), by file and line.
    """
    if not path.exists():
        return []
    rows = []
    for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            raise InputError(f"{path}: line {k}: not a JSON row (cut off by an interrupt? delete the line "
                             "and run again: that row is solved again)") from None
    return rows

"""The `racesim` console script.

Each subcommand group lives in its own module under ``racesim.commands`` and exposes
``register(subparsers)``; this module only assembles them and turns racesim's errors into
one line and an exit status (2 for bad input, 1 for a failed solve), never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from lapmodel.errors import InputError, RacesimError, SolveError

# Order is the order of `racesim --help`.
COMMAND_MODULES: tuple[str, ...] = (
    "racesim.commands.race",
    "racesim.commands.lap",
    "racesim.commands.lapmodel",
    "racesim.commands.replay",
    "racesim.commands.advise",
    "racesim.commands.train",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="racesim",
        description=(
            "Competitor-aware race management for electric endurance racing: solve a lap, "
            "run a race, compare strategies, replay, get advice at the pit wall."
        ),
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that group is not built yet
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"racesim: error: {exc}", file=sys.stderr)
        return 2
    except SolveError as exc:
        print(f"racesim: solve failed: {exc} (status {exc.status}, {exc.iterations} iterations)",
              file=sys.stderr)
        return 1
    except RacesimError as exc:
        print(f"racesim: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("racesim: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

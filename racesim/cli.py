"""The `racesim` console script.

Each subcommand group lives in its own module under ``racesim.commands`` and exposes
``register(subparsers)``; this module only assembles them and turns racesim's errors into
one line and an exit status (2 for bad input, 1 for a failed solve), never a traceback.
"""

from __future__ import annotations

import argparse
import functools
import importlib
import os
import signal
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from lapmodel.errors import InputError, RacesimError, SolveError
from lapmodel.interrupts import interrupt_signal, stop_on_signals, user_interrupted

# Order is the order of `racesim --help`.
COMMAND_MODULES: tuple[str, ...] = (
    "racesim.commands.race",
    "racesim.commands.lap",
    "racesim.commands.lapmodel",
    "racesim.commands.track",
    "racesim.commands.replay",
    "racesim.commands.advise",
    "racesim.commands.train",
)


class HelpFormatter(argparse.HelpFormatter):
    """Help that shows each option's default, unless it has none or its text gives it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (any(action.default is v for v in (None, False, argparse.SUPPRESS)) or "default" in text
                or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


class OneLineParser(argparse.ArgumentParser):
    """A parser whose usage errors are one line naming the option, like every other bad input.

    argparse prints the whole usage before its message; the subcommand's ``--help`` has it.
    Subparsers inherit the class, so every subcommand answers the same way, shows its
    defaults (:class:`HelpFormatter`), and is listed in its parent's ``subcommands``.
    """

    def __init__(self, *args: Any, parent: OneLineParser | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)
        self.subcommands: list[OneLineParser] = []
        if parent is not None:
            parent.subcommands.append(self)

    def add_subparsers(self, **kwargs: Any) -> Any:
        """As argparse's, with each subcommand's parser made by this class and remembered."""
        kwargs.setdefault("parser_class", functools.partial(type(self), parent=self))
        return super().add_subparsers(**kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _VersionAction(argparse.Action):
    """``--version``: read the versions only when asked (the solver's comes off its files)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        from lapmodel.versions import versions_line

        print(versions_line())
        parser.exit(0)


def build_parser() -> OneLineParser:
    """The whole command line: every group's subcommands, each with the defaults in its help."""
    parser = OneLineParser(
        prog="racesim",
        description=(
            "Competitor-aware race management for electric endurance racing: solve a lap, "
            "run a race, compare strategies, replay, get advice at the pit wall."
        ),
    )
    parser.add_argument("--version", action=_VersionAction, nargs=0,
                        help="print racesim's version and its solver stack's (CasADi, IPOPT, NumPy), then exit")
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


def all_parsers(parser: OneLineParser) -> list[OneLineParser]:
    """``parser`` and every subcommand's parser below it, depth first."""
    return [parser] + [p for child in parser.subcommands for p in all_parsers(child)]


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; return its exit status (0, 1 for a failed solve, 2 for bad input)."""
    try:
        status = _run(argv)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return status
    except BrokenPipeError:
        # The reader went away (`racesim ... --json | head`): stop quietly, as `cat` does.
        # Python would flush stdout again at exit and complain, so point it at /dev/null.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a writer killed by the pipe


def _run(argv: Sequence[str] | None) -> int:
    with stop_on_signals():
        try:
            # building the parser imports every command group: a Ctrl-C there is one too
            return _call(build_parser().parse_args(argv))
        except KeyboardInterrupt:
            return _interrupted()
        except ImportError:
            # a compiled module whose initialisation the signal interrupted reports a failed
            # import (pybind11: "initialization failed"), not the KeyboardInterrupt
            if not user_interrupted():
                raise
            return _interrupted()


def _interrupted() -> int:
    signum = interrupt_signal() or signal.SIGINT
    print(f"racesim: interrupted by {signal.Signals(signum).name}; nothing half-written was left "
          "behind, and a resumable command continues where it stopped", file=sys.stderr)
    return 128 + int(signum)  # 130 for Ctrl-C, 143 for SIGTERM


def _call(args: argparse.Namespace) -> int:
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


if __name__ == "__main__":
    sys.exit(main())

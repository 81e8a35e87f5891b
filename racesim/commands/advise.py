"""`racesim advise STATE --car NAME`: the odds of each decision open to a car now.

STATE is a scenario file with a ``[state]`` section, a JSON file, or ``-`` for JSON on
standard input (docs/advise.md has the format).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from typing import TYPE_CHECKING

from lapmodel.errors import InputError

if TYPE_CHECKING:
    from racesim.advise.report import Advice, CandidateOdds, Paired


TAG_NAMES = {"zeta": "ζ"}
"""How a candidate's tags are shown: ζ by its letter, as in the lines under the table."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add `advise` to the racesim command line."""
    p = sub.add_parser(
        "advise", help="the pit wall: odds of each decision open to a car at this lap start",
        description="From a mid-race state, race the rest of the race many times for each "
                    "decision open to --car now (a budget or gap change, stop or not, how much "
                    "to charge), on the same seeds, and call the one most likely to finish "
                    "ahead of every rival; ζ's and the policy's decisions are always rated. "
                    "docs/advise.md has the state format.")
    p.add_argument("state", help="scenario TOML with a [state] section, a state JSON file, or - for JSON on stdin")
    p.add_argument("--car", required=True, help="the car to advise")
    p.add_argument("--scenario", default=None, help="the scenario of a JSON state (overrides its \"scenario\")")
    p.add_argument("--rollouts", type=int, default=200, help="races per candidate (the same seeds for all)")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                   help="processes that run the rollouts, this one included (default: 2, or 1 on one core)")
    p.add_argument("--candidates", nargs="+", default=None, metavar="C",
                   help="decisions to compare: energy=E, gap=G, pit=C (charge), combined with commas; "
                        "ζ's is always added")
    p.add_argument("--policy", default=None, help="a strategy spec whose decision is also rated "
                                                  "(default: the shipped policy, if one exists)")
    p.add_argument("--seed", type=int, default=None, help="seed of the rollout seeds (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_advise)


def cmd_advise(args: argparse.Namespace) -> int:
    """Load the state, run the rollouts, print the call (or the JSON)."""
    import dataclasses

    from racesim.advise.losses import loss_reasons
    from racesim.advise.rollouts import advise, rollout_pool, with_rollout_noise
    from racesim.commands.progress import progress
    from racesim.parallel import ProcessPoolExecutor
    from racesim.scenario import load_state_scenario
    from racesim.setup_cache import prepare_cached

    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed: must be >= 0, got {args.seed}")
    if args.workers < 1:
        raise InputError(f"--workers: must be an integer >= 1, got {args.workers}")
    scenario = load_state_scenario(args.state, args.scenario, sys.stdin)
    with rollout_pool(args.workers) as ex:
        if isinstance(ex, ProcessPoolExecutor):
            ex.start()  # copies of this process, made before the progress bar's thread
        with progress("preparing the race", quiet=args.json) as bar:
            setup = prepare_cached(with_rollout_noise(scenario)[0]) if scenario.state is not None else None

            def on_race(done: int, total: int) -> None:
                if done == 1:
                    bar.stage("rollouts", total=total)
                bar.advance()

            result = advise(scenario, args.car, candidates=args.candidates, rollouts=args.rollouts,
                            seed=args.seed, policy=args.policy, setup=setup, executor=ex, on_race=on_race)
            if setup is not None:
                result = dataclasses.replace(result, loss_reasons=loss_reasons(setup, result))
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        _print(result)
    return 0


def _print(a: Advice) -> None:
    from rich.console import Console

    from racesim.commands.tables import Column, fit_table, percent_interval

    rivals = [v.rival for v in a.candidates[0].vs]
    columns = [Column("", "left"), Column("decision", "left", text=True)]
    if len(rivals) > 1:  # with one rival, ahead of it is P(win)
        columns += [Column(f"ahead of\n{r} %", drop=3) for r in rivals]
    columns += [Column("P(win) %"), Column("margin\ns", drop=2), Column("retired\n%", drop=1)]
    rows = []
    for i, o in enumerate(a.candidates):
        row = ["★" if i == a.recommended else ("✗" if _reason(a, i) else ""),
               o.label + "".join(f" ({TAG_NAMES.get(t, t)})" for t in o.tags)]
        if len(rivals) > 1:
            row += [percent_interval(v.win_prob, v.ci95) for v in o.vs]
        row += [percent_interval(o.win_prob, o.ci95), _num(o.expected_gap_s), f"{100 * o.retired:.0f}"]
        rows.append(row)
    role = "following the car ahead" if a.following else "leading or in free air"
    console = Console()
    table, _ = fit_table(columns, rows, console, title=(
        f"{a.car}, lap {a.lap} ({a.laps_remaining} to go), SoC {100 * a.soc:.1f} %, {role}"))
    console.print(table)
    rec = a.candidates[a.recommended]
    console.print(f"★ call: {rec.label}: P(win) {_odds(rec)}, margin {_num(rec.expected_gap_s)} s"
                  f"{_against(a, a.confidence)}", highlight=False)
    z = a.candidates[a.zeta]
    same = " (the call)" if a.zeta == a.recommended else ""
    console.print(f"ζ would {z.label}: P(win) {_odds(z)}{same}", highlight=False)
    if a.policy is None:
        console.print(f"policy: none ({a.policy_reason})", highlight=False)
    else:
        p = a.candidates[a.policy]
        same = " (the call)" if a.policy == a.recommended else ""
        console.print(f"policy would {p.label}: P(win) {_odds(p)}{same}", highlight=False)
    losers: dict[str, list[int]] = {}
    for i in range(len(a.candidates)):
        if _reason(a, i):  # the candidates that lose the same way share a line
            losers.setdefault(re.sub(r"\d+", "#", _reason(a, i)), []).append(i)
    for group in losers.values():
        first = a.candidates[group[0]].label
        who = first if len(group) == 1 else f"{first} and {len(group) - 1} more like it"
        console.print(f"✗ {who}: {'loses' if len(group) == 1 else 'lose'} every rollout: "
                      f"{_reason(a, group[0])}", highlight=False)
    console.print(f"{a.rollouts} rollouts per candidate, {a.wall_time_s:.1f} s; "
                  "paired comparisons, noise and seeds: --json", highlight=False)


def _against(a: Advice, c: Paired) -> str:
    """How the call compares with the runner-up, in a few words."""
    if c.b is None or c.a == c.b:
        return ""
    name = a.candidates[c.b].label
    if c.verdict == "tie":
        return f"; a tie with {name} (the same result on every seed)"
    if c.verdict == "same odds":
        return f"; the same wins as {name} on every seed, {c.gap_diff_s:+.2f} s of margin"
    if c.verdict == "too close to call":
        return f"; too close to call against {name} (P(better) {c.p_better:.2f})"
    return f"; {100 * c.win_prob_diff:+.0f} % P(win) over {name} on the same seeds"


def _reason(a: Advice, i: int) -> str:
    return a.loss_reasons[i] if i < len(a.loss_reasons) else ""


def _odds(o: CandidateOdds) -> str:
    return f"{100 * o.win_prob:.0f} % ({100 * o.ci95[0]:.0f}-{100 * o.ci95[1]:.0f})"


def _num(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:+.2f}"

"""`racesim advise STATE --car NAME`: the odds of each decision open to a car now.

STATE is a scenario file with a ``[state]`` section, a JSON file, or ``-`` for JSON on
standard input (docs/advise.md has the format).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import TYPE_CHECKING

from lapmodel.errors import InputError

if TYPE_CHECKING:
    from racesim.advise.report import Advice, Paired


def register(sub: argparse._SubParsersAction) -> None:
    """Add `advise` to the racesim command line."""
    p = sub.add_parser("advise", help="the pit wall: odds of each decision open to a car at this lap start")
    p.add_argument("state", help="scenario TOML with a [state] section, a state JSON file, or - for JSON on stdin")
    p.add_argument("--car", required=True, help="the car to advise")
    p.add_argument("--scenario", default=None, help="the scenario of a JSON state (overrides its \"scenario\")")
    p.add_argument("--rollouts", type=int, default=200, help="races per candidate (the same seeds for all)")
    p.add_argument("--workers", type=int, default=1, help="processes that run the rollouts, this one included")
    p.add_argument("--candidates", nargs="+", default=None, metavar="C",
                   help="decisions to compare: energy=E, gap=G, pit=C (charge), combined with commas; "
                        "ζ's is always added")
    p.add_argument("--policy", default=None, help="a strategy spec whose decision is also rated "
                                                  "(default: the shipped policy, if one exists)")
    p.add_argument("--seed", type=int, default=None, help="seed of the rollout seeds (default: the scenario's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_advise)


def cmd_advise(args: argparse.Namespace) -> int:
    """Load the state, run the rollouts, print the table (or the JSON)."""
    from racesim.advise.rollouts import advise
    from racesim.scenario import load_state_scenario

    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed: must be >= 0, got {args.seed}")
    if args.workers < 1:
        raise InputError(f"--workers: must be an integer >= 1, got {args.workers}")
    scenario = load_state_scenario(args.state, args.scenario, sys.stdin)
    result = advise(scenario, args.car, candidates=args.candidates, rollouts=args.rollouts,
                    workers=args.workers, seed=args.seed, policy=args.policy)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    else:
        _print(result)
    return 0


def _print(a: Advice) -> None:
    from rich.console import Console
    from rich.table import Table

    rivals = [v.rival for v in a.candidates[0].vs]
    role = "following (gap targets)" if a.following else "leading or in free air (budgets)"
    table = Table(title=f"{a.car}, lap {a.lap} ({a.laps_remaining} to go), SoC {100 * a.soc:.1f} %, {role}")
    table.add_column("")
    table.add_column("decision", justify="left")
    for r in rivals:
        table.add_column(f"P(ahead of {r}) \\[95 %]", justify="right")
    if len(rivals) > 1:
        table.add_column("P(ahead of all) \\[95 %]", justify="right")
    table.add_column("expected gap s", justify="right")
    table.add_column("retired", justify="right")
    for i, o in enumerate(a.candidates):
        mark = "★" if i == a.recommended else ""
        name = o.label + "".join(f" ({t})" for t in o.tags)
        cells = [f"{v.win_prob:.3f} [{v.ci95[0]:.3f}, {v.ci95[1]:.3f}]" for v in o.vs]
        if len(rivals) > 1:
            cells.append(f"{o.win_prob:.3f} [{o.ci95[0]:.3f}, {o.ci95[1]:.3f}]")
        table.add_row(mark, name, *cells, _num(o.expected_gap_s), f"{100 * o.retired:.0f} %")
    console = Console()
    console.print(table)
    rec, c = a.candidates[a.recommended], a.confidence
    line = f"★ recommended: {rec.label}: P(win) {rec.win_prob:.3f} [{rec.ci95[0]:.3f}, {rec.ci95[1]:.3f}]"
    if c.b is not None:
        line += f"; against the runner-up ({a.candidates[c.b].label}) {_paired(c)}"
    console.print(line)
    z = a.candidates[a.zeta]
    console.print(f"ζ would: {z.label}: P(win) {z.win_prob:.3f} [{z.ci95[0]:.3f}, {z.ci95[1]:.3f}]; "
                  f"the recommendation against it {_paired(a.recommended_vs_zeta)}")
    if a.policy is None or a.policy_vs_zeta is None:
        console.print(f"policy: none ({a.policy_reason})")
    else:
        p = a.candidates[a.policy]
        console.print(f"policy {a.policy_spec} would: {p.label}: P(win) {p.win_prob:.3f} "
                      f"[{p.ci95[0]:.3f}, {p.ci95[1]:.3f}]; against ζ {_paired(a.policy_vs_zeta)}")
    console.print(f"{a.rollouts} rollouts per candidate on {a.workers} process(es), noise {a.noise}, "
                  f"{a.wall_time_s:.2f} s")


def _paired(c: Paired) -> str:
    if c.a == c.b:
        return "(the same decision)"
    return (f"{c.win_prob_diff:+.3f} on the same seeds [{c.diff_ci95[0]:+.3f}, {c.diff_ci95[1]:+.3f}], "
            f"P(better) {c.p_better:.2f}, intervals {'overlap' if c.intervals_overlap else 'do not overlap'}, "
            f"gap {c.gap_diff_s:+.2f} s")


def _num(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:+.2f}"

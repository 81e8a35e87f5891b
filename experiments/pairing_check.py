"""Does the pairing reproduce the follower's solve? A table of the Stackelberg laps' JSON files.

``racesim lap nash --method stackelberg --json`` reports, beside the pairing's figures of the
follower (its lap time with the priced delay of its violations, and its energy by the
pairing's inverse dynamics), the follower NLP's own (``answer_nlp``: the plan's lap plus the
NLP's delay variable, and the energy of the NLP's own force split). This script prints both
differences for every such file in a folder, with the follower's energy overrun against its
free slack (``lapmodel.nash.plans.ENERGY_SLACK``) and the delay the pairing prices for it.

    python -m experiments.pairing_check experiments/results
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from experiments.common import run
from lapmodel.errors import InputError


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folder", help="a folder of `racesim lap nash --method stackelberg --json` outputs")
    args = ap.parse_args(argv)
    from lapmodel.nash.plans import ENERGY_SLACK

    folder = Path(args.folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder")
    rows = []
    for path in sorted(folder.glob("*.json")):
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            continue
        if not isinstance(d, dict) or d.get("method") != "stackelberg" or "answer_nlp" not in d:
            continue
        f = 1 if d["leader"] == "A" else 0
        v = d["violations"]["follower"]
        rows.append(f"| {path.name} | {d['answer_nlp']['lap_time_s'] - d['lap_time_s'][f]:+.1e} "
                    f"| {d['answer_nlp']['energy_used'] - d['energy_used'][f]:+.1e} "
                    f"| {v['energy_overrun'] - ENERGY_SLACK:+.1e} | {v['delay_s']:.1e} |")
    if not rows:
        raise InputError(f"{folder}: no `racesim lap nash --method stackelberg --json` output in it")
    print("| file | NLP's arrival minus the pairing's (s) | NLP's energy minus the pairing's "
          "| overrun beyond the free slack | the pairing's delay (s) |\n|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    run("experiments.pairing_check", main)

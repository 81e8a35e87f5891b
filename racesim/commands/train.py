"""`racesim train FILE --out DIR`: train a PPO policy against the opponent pool."""

from __future__ import annotations

import argparse
import json
import os
import time


def register(sub: argparse._SubParsersAction) -> None:
    """Add `train` to the racesim command line."""
    p = sub.add_parser(
        "train", help="train a PPO race strategy against an opponent pool",
        description="Train a PPO policy in the race simulator against a growing pool of "
                    "opponents (fictitious self-play), resuming from --out when it holds a "
                    "checkpoint; writes the policy, the pool and its learning curves.")
    p.add_argument("file", help="training TOML file (e.g. scenarios/train.toml)")
    p.add_argument("--out", required=True,
                   help="run directory: policy, pool/, checkpoint/ (resumed if present), curves")
    p.add_argument("--timesteps", type=int, default=None,
                   help="override train.total_timesteps (the hard budget of learner decisions)")
    p.add_argument("--seed", type=int, default=None,
                   help="override train.seed (the network's initial weights, the races, the evaluation seeds)")
    p.add_argument("--workers", type=int, default=1,
                   help="processes that step the races and race the evaluations (default: 1, this "
                        "process; on 2 cores two are slower, docs/rl.md); the policy is the same for any number")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    """Train with a progress bar; print where the policy and the curves are."""
    import dataclasses

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from lapmodel.errors import InputError
    from lapmodel.files import check_out_dir
    from lapmodel.interrupts import signals_held
    from racesim.rl.config import load_train_config

    if args.workers < 1:
        raise InputError(f"--workers: must be an integer >= 1, got {args.workers}")
    out = check_out_dir(args.out)
    cfg = load_train_config(args.file)
    if args.timesteps is not None:
        if args.timesteps < 1:
            raise InputError(f"--timesteps: must be >= 1, got {args.timesteps}")
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, total_timesteps=args.timesteps))
    if args.seed is not None:
        if args.seed < 0:
            raise InputError(f"--seed: must be >= 0, got {args.seed}")
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, seed=args.seed))
    # the machine is shared: one BLAS thread (set before torch loads)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from lapmodel.numerics import pin_cpu_kernels

    pin_cpu_kernels()  # before the first torch operation
    with signals_held():  # a Ctrl-C inside torch's import would abort it (lapmodel.interrupts)
        from racesim.rl.train import train

    console = Console(stderr=True, quiet=args.json)
    start = time.monotonic()
    with Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console, transient=args.json) as progress:
        task = progress.add_task("learner decisions", total=cfg.train.total_timesteps)
        result = train(cfg, out, on_progress=lambda n: progress.update(task, completed=n),
                       workers=args.workers)
    files = [str(f) for f in result.files]
    summary = {"timesteps": result.timesteps, "stopped": result.stopped, "pool": list(result.pool),
               "wall_time_s": round(time.monotonic() - start, 1),
               "time_split_s": {k: round(v, 1) for k, v in result.time_s.items()}, "files": files}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        console = Console()
        console.print(f"trained {result.timesteps} decisions ({result.stopped}) in "
                      f"{summary['wall_time_s']} s; pool: {', '.join(result.pool)}")
        if result.time_s:
            console.print("of which " + ", ".join(f"{k} {v:.0f} s" for k, v in result.time_s.items()))
        console.print(f"outputs: {', '.join(files)}")
    return 0

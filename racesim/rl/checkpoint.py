"""Checkpoints and training curves of a run directory, without pickled objects.

``DIR/checkpoint/step-N/`` holds ``policy.safetensors`` (the whole SB3 policy's state dict:
trunk, heads, value net, log std), ``optimizer.pt`` (Adam's state dict; read back with
``torch.load(weights_only=True)``, which refuses anything but tensors and containers) and
``state.json`` (counters, pool members and their win rates, curve rows). ``latest.json``
names the newest step and is replaced atomically after the step is complete, so an
interrupted write leaves the previous checkpoint in force. ``DIR/curves.parquet`` and
``DIR/curves.png`` are the training curves (one row per evaluation and opponent).
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa

from lapmodel.digest import check as check_digest
from lapmodel.digest import file_digest, stamp
from lapmodel.errors import ArtifactError
from lapmodel.files import jsonable, write_parquet, write_text, write_via
from racesim.rl.pool import Member

if TYPE_CHECKING:
    from matplotlib.figure import Figure
    from stable_baselines3 import PPO

    from racesim.rl.pool import OpponentPool

SCHEMA = "racesim-ppo-checkpoint/2"
"""Version 2 adds the digests of state.json and of the step's files (:mod:`lapmodel.digest`)."""
_STEP_FILES = ("policy.safetensors", "optimizer.pt")


@dataclass(frozen=True)
class RunState:
    """Counters of a run, in learner decisions (timesteps)."""

    timesteps: int = 0
    last_eval: int = 0
    last_admit: int = 0
    next_member: int = 1


def save(out: Path, model: PPO, state: RunState, pool: OpponentPool, curves: list[dict],
         physics_hash: str) -> Path:
    """Write a complete checkpoint step, then point ``latest.json`` at it."""
    import torch
    from safetensors.torch import save_file

    root = out / "checkpoint"
    step = root / f"step-{state.timesteps}"
    if step.exists():
        shutil.rmtree(step)
    step.mkdir(parents=True)
    # state_dict shares the trunk under three names; safetensors wants distinct storage
    tensors = {k: v.detach().clone().contiguous() for k, v in model.policy.state_dict().items()}
    write_via(step / "policy.safetensors", lambda tmp: save_file(tensors, tmp))
    optimizer = model.policy.optimizer.state_dict()
    write_via(step / "optimizer.pt", lambda tmp: torch.save(optimizer, tmp))
    doc = {"schema": SCHEMA, "physics_hash": physics_hash, **asdict(state),
           "pool": [{"name": m.name, "spec": m.spec} for m in pool.members],
           "win_rates": pool.win_rates, "curves": curves,
           "files_sha256": {name: file_digest(step / name) for name in _STEP_FILES}}
    write_text(json.dumps(stamp(jsonable(doc))) + "\n", step / "state.json")
    write_text(json.dumps({"step": step.name}) + "\n", root / "latest.json")
    for old in root.glob("step-*"):
        if old != step:
            shutil.rmtree(old, ignore_errors=True)
    return step


def load(out: Path, model: PPO, physics_hash: str
         ) -> tuple[RunState, list[Member], dict[str, float], list[dict]] | None:
    """Restore the newest checkpoint into ``model``; None when the directory has none.

    Raises:
        ArtifactError: the checkpoint is damaged, of another schema or network, or was
            made with other physics than this run's race.
    """
    import torch
    from safetensors.torch import load_file

    latest = out / "checkpoint" / "latest.json"
    if not latest.is_file():
        return None
    try:
        step = out / "checkpoint" / json.loads(latest.read_text(encoding="utf-8"))["step"]
        doc = json.loads((step / "state.json").read_text(encoding="utf-8"))
        if doc.get("schema") != SCHEMA:
            raise ArtifactError(f"{step / 'state.json'}: schema: expected {SCHEMA!r}, got {doc.get('schema')!r}")
        check_digest(doc, str(step / "state.json"))
        for name in _STEP_FILES:
            if (doc.get("files_sha256") or {}).get(name) != file_digest(step / name):
                raise ArtifactError(f"{step / name}: files_sha256: not the file this checkpoint was written "
                                    "with; restore it or train into a new --out directory")
        if doc.get("physics_hash") != physics_hash:
            raise ArtifactError(f"{step / 'state.json'}: physics_hash: this run was trained on other physics "
                                f"({str(doc.get('physics_hash'))[:16]}…, the race now has {physics_hash[:16]}…); "
                                f"train into a new --out directory")
        model.policy.load_state_dict(load_file(str(step / "policy.safetensors")))
        model.policy.optimizer.load_state_dict(torch.load(step / "optimizer.pt", weights_only=True))
        state = RunState(int(doc["timesteps"]), int(doc["last_eval"]), int(doc["last_admit"]),
                         int(doc["next_member"]))
        members = [Member(str(m["name"]), str(m["spec"])) for m in doc["pool"]]
        rates = {str(k): float(v) for k, v in doc["win_rates"].items()}
        curves = list(doc.get("curves", []))
    except ArtifactError:
        raise
    except Exception as exc:  # a damaged checkpoint is the user's to fix, by name
        raise ArtifactError(f"{out / 'checkpoint'}: cannot resume: {type(exc).__name__}: {exc}") from None
    return state, members, rates, curves


_CURVE_SCHEMA = pa.schema([
    ("timesteps", pa.int64()), ("opponent", pa.string()), ("races", pa.int32()),
    ("learner_win_rate", pa.float64()), ("opponent_win_rate", pa.float64()),
    ("learner_wins_first_seat", pa.int32()), ("learner_wins_second_seat", pa.int32()),
    ("mean_gap_s", pa.float64()), ("pool_size", pa.int32()), ("admitted", pa.bool_()),
    ("ep_rew_mean", pa.float64()),
])


def write_curves(out: Path, curves: list[dict], admit_rate: float = 0.7) -> list[Path]:
    """curves.parquet (one row per evaluation and opponent) and curves.png.

    Args:
        out: the run directory.
        curves: the evaluation rows.
        admit_rate: the win rate against every member that admits the learner to the pool
            (``[pool] admit_rate``), drawn as a line.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    cols = {name: [_none_if_nan(r.get(name)) for r in curves] for name in _CURVE_SCHEMA.names}
    files = [write_parquet(pa.Table.from_pydict(cols, schema=_CURVE_SCHEMA), out / "curves.parquet", compression="zstd")]
    fig = curves_figure(curves, admit_rate)
    files.append(write_via(out / "curves.png", lambda tmp: FigureCanvasAgg(fig).print_png(
        tmp, metadata={"Software": None})))
    return files


def curves_figure(curves: list[dict], admit_rate: float = 0.7) -> Figure:
    """The learning curves: win rate against each member over training, and the episode
    reward with the pool's size (a whole number of members)."""
    from matplotlib import colormaps
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(8, 6.4), dpi=110, layout="constrained")
    ax, bx = fig.subplots(2, 1, sharex=True)
    names = list(dict.fromkeys(r["opponent"] for r in curves))
    # the strategies in colours of their own; the learner's frozen copies in shades of one
    # colour, lighter the later, so that eleven members never share a colour
    frozen = [n for n in names if n.startswith("pool-")]
    fixed = [n for n in names if n not in frozen]
    shade = colormaps["viridis"]
    style = {n: {"color": f"C{i % 10}", "marker": ".", "lw": 1.2} for i, n in enumerate(fixed)}
    style.update({n: {"color": shade(0.15 + 0.7 * k / max(len(frozen) - 1, 1)), "marker": ".",
                      "ms": 3, "lw": 0.9, "ls": "--"} for k, n in enumerate(frozen)})
    for name in names:
        rows = [r for r in curves if r["opponent"] == name]
        ax.plot([r["timesteps"] for r in rows], [_f(r["learner_win_rate"]) for r in rows], label=name,
                **style[name])
    ax.axhline(admit_rate, color="grey", lw=0.8, ls=":",
               label=f"{admit_rate:g}: beat every member\nto join the pool")
    ax.set_ylabel("learner win rate")
    ax.set_ylim(-0.02, 1.02)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), title="against", title_fontsize=7)
    evals = {r["timesteps"]: r for r in curves}
    steps = sorted(evals)
    bx.plot(steps, [_f(evals[s]["ep_rew_mean"]) for s in steps], color="k", label="mean episode reward")
    bx.set_ylabel("mean episode reward")
    bx.set_xlabel("learner decisions (timesteps)")
    tx = bx.twinx()
    tx.step(steps, [evals[s]["pool_size"] for s in steps], where="post", color="tab:red")
    tx.set_ylabel("pool size (members)", color="tab:red")
    tx.yaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle("PPO against the opponent pool: win rate per member, reward, pool size", fontsize=10)
    return fig


def _f(v: Any) -> float:
    return float("nan") if v is None else float(v)


def _none_if_nan(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v



"""The policy network for SB3's PPO: one shared trunk, a separate head per action.

Layout (de Vries et al., Sec. IV: "a common base with separate heads for each action"):

    obs ──► trunk: Linear-Tanh x len(trunk) ──┬─► head_0: Linear-Tanh-Linear ─► mean a_0
             (shared by actor and critic)     ├─► head_1: Linear-Tanh-Linear ─► mean a_1
                                              ├─► head_2: Linear-Tanh-Linear ─► mean a_2
                                              └─► value: Linear ─► V(s)

:class:`HeadsPolicy` is an ``ActorCriticPolicy`` whose features extractor is the trunk
(``share_features_extractor=True``, empty ``net_arch``) and whose ``action_net`` is
:class:`SeparateHeads`: three small MLPs that share nothing but their input, each giving
one action's mean. The Gaussian's log standard deviations are state-independent, one per
action (SB3's DiagGaussian). :func:`export_actor` turns the actor into plain numpy arrays
for strategies.ppo.policy, which runs it without torch.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from torch import nn

ACTIVATION = "tanh"


class Trunk(BaseFeaturesExtractor):
    """The shared base: Linear-Tanh layers of the given widths."""

    def __init__(self, observation_space: spaces.Box, widths: tuple[int, ...] = (64, 64)) -> None:
        super().__init__(observation_space, features_dim=int(widths[-1]))
        layers: list[nn.Module] = []
        d = _flat_size(observation_space)
        for w in widths:
            layers += [nn.Linear(d, int(w)), nn.Tanh()]
            d = int(w)
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Features of a batch of observations."""
        return self.net(obs)


class SeparateHeads(nn.Module):
    """One Linear-Tanh-Linear head per action; their outputs concatenated."""

    def __init__(self, in_dim: int, n_actions: int, hidden: int) -> None:
        super().__init__()
        self.heads = nn.ModuleList(
            nn.Sequential(nn.Linear(in_dim, hidden), nn.Tanh(), nn.Linear(hidden, 1))
            for _ in range(n_actions))

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        """Action means, shape (batch, n_actions)."""
        return torch.cat([h(latent) for h in self.heads], dim=-1)

    def linears(self) -> list[tuple[nn.Linear, nn.Linear]]:
        """Each head's (hidden, output) layers, in action order."""
        pairs = []
        for head in self.heads:
            hidden, output = (m for m in head.modules() if isinstance(m, nn.Linear))
            pairs.append((hidden, output))
        return pairs


class HeadsPolicy(ActorCriticPolicy):
    """SB3 actor-critic with a shared :class:`Trunk` and :class:`SeparateHeads`.

    Args:
        trunk: widths of the trunk's layers.
        head_hidden: width of each head's hidden layer.
        *args, **kwargs: passed to ``ActorCriticPolicy`` (optimizer class and kwargs etc.).
    """

    def __init__(self, *args: Any, trunk: tuple[int, ...] = (64, 64), head_hidden: int = 32,
                 **kwargs: Any) -> None:
        self.trunk_widths = tuple(int(w) for w in trunk)
        self.head_hidden = int(head_hidden)
        kwargs.update(features_extractor_class=Trunk,
                      features_extractor_kwargs={"widths": self.trunk_widths},
                      net_arch={"pi": [], "vf": []}, share_features_extractor=True)
        super().__init__(*args, **kwargs)

    def _build(self, lr_schedule: Schedule) -> None:
        super()._build(lr_schedule)
        heads = SeparateHeads(self.mlp_extractor.latent_dim_pi, _flat_size(self.action_space), self.head_hidden)
        self.action_net = heads
        if self.ortho_init:  # as SB3 does for its action net: small outputs at the start
            for hidden, output in heads.linears():
                hidden.apply(lambda m: self.init_weights(m, gain=np.sqrt(2)))
                output.apply(lambda m: self.init_weights(m, gain=0.01))
        # the heads replaced SB3's action net: the optimizer must see their parameters.
        # SB3's own _build makes the same call: its optimizer_class is typed as the base
        # Optimizer, whose constructor takes no lr.
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1),  # type: ignore[call-arg]
                                              **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(trunk=self.trunk_widths, head_hidden=self.head_hidden)
        for key in ("features_extractor_class", "features_extractor_kwargs", "net_arch",
                    "share_features_extractor"):
            data.pop(key, None)
        return data


def architecture(policy: HeadsPolicy) -> dict[str, Any]:
    """The sidecar's description of the network (what the numpy forward needs)."""
    return {"trunk": list(policy.trunk_widths), "head_hidden": policy.head_hidden,
            "activation": ACTIVATION, "n_actions": _flat_size(policy.action_space),
            "obs_dim": _flat_size(policy.observation_space)}


def export_actor(policy: HeadsPolicy) -> dict[str, np.ndarray]:
    """The actor's parameters as float32 numpy arrays, named for strategies.ppo.policy.

    ``trunk.{i}.weight|bias``, ``head.{j}.{0|1}.weight|bias``, ``log_std``.
    """
    trunk, heads = policy.features_extractor, policy.action_net
    if not isinstance(trunk, Trunk) or not isinstance(heads, SeparateHeads):
        raise TypeError(f"export_actor: expected a Trunk and SeparateHeads, got "
                        f"{type(trunk).__name__} and {type(heads).__name__}")
    out: dict[str, np.ndarray] = {}
    linears = [m for m in trunk.net if isinstance(m, nn.Linear)]
    for i, lin in enumerate(linears):
        out[f"trunk.{i}.weight"] = lin.weight.detach().cpu().numpy().astype(np.float32)
        out[f"trunk.{i}.bias"] = lin.bias.detach().cpu().numpy().astype(np.float32)
    for j, pair in enumerate(heads.linears()):
        for k, lin in enumerate(pair):
            out[f"head.{j}.{k}.weight"] = lin.weight.detach().cpu().numpy().astype(np.float32)
            out[f"head.{j}.{k}.bias"] = lin.bias.detach().cpu().numpy().astype(np.float32)
    out["log_std"] = policy.log_std.detach().cpu().numpy().astype(np.float32)
    return out


def _flat_size(space: spaces.Space) -> int:
    """The number of scalars in one element of a (Box) space."""
    if space.shape is None:
        raise ValueError(f"{type(space).__name__}: a space without a shape has no flat size")
    return int(np.prod(space.shape))

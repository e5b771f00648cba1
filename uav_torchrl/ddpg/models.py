"""DRL-EC3's networks (Liu et al., JSAC 2018): centralised actor and critic, 400-300 ReLU MLPs.

The actor reads the global state ``"state"`` [B, 4K] (x/area, y/area, scaled RSS, link ok of
every UAV, as the env lays it out) and outputs all K UAVs' actions at once: a tanh layer of
2K units mapped affinely onto the env's bounds, direction in [-pi, pi] rad and fraction in
[0, 1] of the maximum move, written to ``("agents", "action")`` [B, K, 2].

The critic reads the state and the joint action. The joint action enters as each UAV's planned
displacement in units of a full move, (fraction cos(direction), fraction sin(direction)): a
smooth, one-to-one image of the action wherever it matters (the direction is irrelevant when the
fraction is 0, and +pi and -pi are the same move), so the critic does not have to learn the
wrap-around of the angle.
"""

from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from uav_torchrl.envs import UAVEnvConfig

STATE_KEY = "state"
ACTION_KEY = ("agents", "action")
VALUE_KEY = "state_action_value"
STATE_FEATURES = 4  # per UAV in the env's "state": x, y, scaled RSS, link ok


def mlp(in_features: int, hidden: tuple[int, ...], out_features: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = in_features
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


class Ec3Actor(nn.Module):
    """state [..., 4K] -> action [..., K, 2] (direction rad in [-pi, pi], fraction in [0, 1])."""

    def __init__(self, num_uavs: int, hidden: tuple[int, ...] = (400, 300)) -> None:
        super().__init__()
        self.num_uavs = num_uavs
        self.net = mlp(STATE_FEATURES * num_uavs, tuple(hidden), 2 * num_uavs)
        # DDPG (Lillicrap et al. 2016): small final layer so the initial policy is near the centre
        nn.init.uniform_(self.net[-1].weight, -3e-3, 3e-3)
        nn.init.uniform_(self.net[-1].bias, -3e-3, 3e-3)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        u = torch.tanh(self.net(state)).unflatten(-1, (self.num_uavs, 2))  # (-1, 1)
        direction = math.pi * u[..., 0]
        fraction = 0.5 * (u[..., 1] + 1.0)
        return torch.stack([direction, fraction], -1)


def joint_displacement(action: torch.Tensor) -> torch.Tensor:
    """[..., K, 2] (direction, fraction) -> [..., 2K] displacement in units of a full move."""
    d, f = action[..., 0], action[..., 1]
    return torch.stack([f * torch.cos(d), f * torch.sin(d)], -1).flatten(-2)


class Ec3Critic(nn.Module):
    """(state [..., 4K], action [..., K, 2]) -> Q [..., 1]."""

    def __init__(self, num_uavs: int, hidden: tuple[int, ...] = (400, 300)) -> None:
        super().__init__()
        self.net = mlp(STATE_FEATURES * num_uavs + 2 * num_uavs, tuple(hidden), 1)
        nn.init.uniform_(self.net[-1].weight, -3e-3, 3e-3)
        nn.init.uniform_(self.net[-1].bias, -3e-3, 3e-3)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([state, joint_displacement(action)], -1))


def make_ec3_actor(config: UAVEnvConfig, hidden: tuple[int, ...] = (400, 300)) -> TensorDictModule:
    """Deterministic centralised actor: reads "state", writes ("agents", "action")."""
    if config.action_mode != "continuous":
        raise ValueError(f"DRL-EC3 needs action_mode='continuous' (the env has {config.action_mode!r})")
    return TensorDictModule(Ec3Actor(config.num_uavs, hidden), in_keys=[STATE_KEY], out_keys=[ACTION_KEY])


def make_ec3_critic(config: UAVEnvConfig, hidden: tuple[int, ...] = (400, 300)) -> TensorDictModule:
    """Centralised critic: reads "state" and ("agents", "action"), writes "state_action_value" [B, 1]."""
    return TensorDictModule(Ec3Critic(config.num_uavs, hidden), in_keys=[STATE_KEY, ACTION_KEY], out_keys=[VALUE_KEY])

"""DRL-EC3's networks (Liu et al., JSAC 2018): centralised actor and critic, 400-300 ReLU MLPs.

The actor reads the env's global state ``"state"`` [B, S] (with ``state: jsac``, the JSAC
state: every PoI's coverage score so far and covered flag now, every UAV's position and energy
used, S = 2N + 3K; with ``state: uav``, x/area, y/area, scaled RSS, link ok of every UAV, S = 4K)
and outputs all K UAVs' actions at once: a tanh layer of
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

from uav_torchrl.envs import UAVEnvConfig, state_size

STATE_KEY = "state"
ACTION_KEY = ("agents", "action")
VALUE_KEY = "state_action_value"
STATE_FEATURES = 4  # per UAV in the env's "state: uav": x, y, scaled RSS, link ok


def mlp(in_features: int, hidden: tuple[int, ...], out_features: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    width = in_features
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, out_features))
    return nn.Sequential(*layers)


HEADS = ("vector", "angle")


class Ec3Actor(nn.Module):
    """state [..., S] -> action [..., K, 2] (direction rad in [-pi, pi], fraction in [0, 1]); S = 4K by default.

    head "vector" (default): 3 outputs per UAV, a heading vector (a, b) and g; direction =
    atan2(b, a) (smooth everywhere, no seam at +-pi, and a straight line to a point is a linear
    function of the position) and fraction = (tanh(g) + 1) / 2. head "angle": 2 tanh outputs per
    UAV mapped affinely onto [-pi, pi] x [0, 1] (a move west sits at the saturated end of tanh).
    """

    def __init__(self, num_uavs: int, hidden: tuple[int, ...] = (400, 300), state_features: int | None = None,
                 head: str = "vector") -> None:
        super().__init__()
        if head not in HEADS:
            raise ValueError(f"head={head!r}: allowed values are {HEADS}")
        self.num_uavs, self.head = num_uavs, head
        per_uav = 3 if head == "vector" else 2
        self.net = mlp(state_features or STATE_FEATURES * num_uavs, tuple(hidden), per_uav * num_uavs)
        last = self.net[-1]
        # DDPG (Lillicrap et al. 2016): small final layer so the initial policy is near the centre;
        # the heading vector keeps PyTorch's default init (its scale sets only how fast it turns)
        small = torch.ones(num_uavs, per_uav, dtype=torch.bool)
        if head == "vector":
            small[:, :2] = False
        small = small.flatten()
        with torch.no_grad():
            last.weight[small] = torch.empty_like(last.weight[small]).uniform_(-3e-3, 3e-3)
            last.bias[small] = torch.empty_like(last.bias[small]).uniform_(-3e-3, 3e-3)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        if self.head == "vector":
            z = self.net(state).unflatten(-1, (self.num_uavs, 3))
            direction = torch.atan2(z[..., 1], z[..., 0])
            fraction = 0.5 * (torch.tanh(z[..., 2]) + 1.0)
            return torch.stack([direction, fraction], -1)
        u = torch.tanh(self.net(state)).unflatten(-1, (self.num_uavs, 2))  # (-1, 1)
        direction = math.pi * u[..., 0]
        fraction = 0.5 * (u[..., 1] + 1.0)
        return torch.stack([direction, fraction], -1)


def joint_displacement(action: torch.Tensor) -> torch.Tensor:
    """[..., K, 2] (direction, fraction) -> [..., 2K] displacement in units of a full move."""
    d, f = action[..., 0], action[..., 1]
    return torch.stack([f * torch.cos(d), f * torch.sin(d)], -1).flatten(-2)


class Ec3Critic(nn.Module):
    """(state [..., S], action [..., K, 2]) -> Q [..., 1]; S = 4K by default.

    The action enters as each UAV's displacement in units of a full move and, when ``xy_start``
    is given, also as the point it is sent to: (x, y) / area read from the state at
    [xy_start, xy_start + 2K) (layout x..., y...) plus ``move_scale`` (= max move / area) times
    the displacement. Crossing the border and covering a PoI are then simple functions of the
    critic's input (our choice; the JSAC critic reads the state and the action).
    """

    def __init__(self, num_uavs: int, hidden: tuple[int, ...] = (400, 300), state_features: int | None = None,
                 xy_start: int | None = None, move_scale: float = 0.0) -> None:
        super().__init__()
        self.num_uavs, self.xy_start, self.move_scale = num_uavs, xy_start, float(move_scale)
        extra = 4 * num_uavs if xy_start is not None else 2 * num_uavs
        self.net = mlp((state_features or STATE_FEATURES * num_uavs) + extra, tuple(hidden), 1)
        nn.init.uniform_(self.net[-1].weight, -3e-3, 3e-3)
        nn.init.uniform_(self.net[-1].bias, -3e-3, 3e-3)

    def forward(self, state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        move = joint_displacement(action)  # [..., 2K]: dx0, dy0, dx1, dy1, ...
        if self.xy_start is None:
            return self.net(torch.cat([state, move], -1))
        k = self.num_uavs
        xy = state[..., self.xy_start : self.xy_start + 2 * k].unflatten(-1, (2, k)).transpose(-1, -2)  # [..., K, 2]
        target = (xy + self.move_scale * move.unflatten(-1, (k, 2))).flatten(-2)
        return self.net(torch.cat([state, move, target], -1))


def wrap_action(action: torch.Tensor) -> torch.Tensor:
    """[..., K, 2]: direction wrapped into [-pi, pi) (so noise turns the heading, never piles it up
    at +-pi), fraction clamped to [0, 1]."""
    direction = torch.remainder(action[..., 0] + math.pi, 2 * math.pi) - math.pi
    return torch.stack([direction, action[..., 1].clamp(0.0, 1.0)], -1)


def make_ec3_actor(config: UAVEnvConfig, hidden: tuple[int, ...] = (400, 300), head: str = "vector") -> TensorDictModule:
    """Deterministic centralised actor: reads "state", writes ("agents", "action")."""
    if config.action_mode != "continuous":
        raise ValueError(f"DRL-EC3 needs action_mode='continuous' (the env has {config.action_mode!r})")
    actor = Ec3Actor(config.num_uavs, hidden, state_size(config), head)
    return TensorDictModule(actor, in_keys=[STATE_KEY], out_keys=[ACTION_KEY])


def make_ec3_critic(config: UAVEnvConfig, hidden: tuple[int, ...] = (400, 300), targets: bool = True) -> TensorDictModule:
    """Centralised critic: reads "state" and ("agents", "action"), writes "state_action_value" [B, 1].
    ``targets``: also feed the points the UAVs are sent to (see Ec3Critic)."""
    xy_start = (2 * config.num_zones if config.state == "jsac" else 0) if targets else None
    critic = Ec3Critic(config.num_uavs, hidden, state_size(config), xy_start, config.step_length_m / config.area_m)
    return TensorDictModule(critic, in_keys=[STATE_KEY, ACTION_KEY], out_keys=[VALUE_KEY])

"""The team navigator's loop: MAPPO over goal actions, from TorchRL's parts (``loss=mappo``).

    collect whole episodes of decisions (Collector over the batched env + GoalActions, the
    ProbabilisticActor sampling one joint goal per decision)
    -> GAE on the centralised critic's team value, the advantage shared by the UAVs
    -> ppo_epochs passes of minibatches (SamplerWithoutReplacement), ClipPPOLoss, Adam, clipping
    -> validate (greedy, validation seeds, the plain env through GoalPolicy), keep the best,
       checkpoint; at the end the final evaluation on the test seeds.
An optional warm start (``warm_start.*``) first imitates the breeder GA's targets.
Frames are scenario-slots, as in the DQN loop: one decision is ``team.decision_every`` frames.
"""

from __future__ import annotations

import os
import time
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModule
from torchrl._utils import timeit
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import TransformedEnv
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm import tqdm

from uav_torchrl.envs import UAVNavigationEnv
from uav_torchrl.envs.goals import GOAL_KEY, GoalActions, GoalPolicy
from uav_torchrl.models.team import ExclusiveCategorical, TeamActor, TeamCritic

ACTOR_KEYS = ["team_map", "team_cells", ("agents", "team_obs"), ("agents", "travel"), ("agents", "goal_mask")]
CRITIC_KEYS = ["team_map", "team_cells", ("agents", "team_obs")]
LOG_PROB_KEY = ("agents", "goal_log_prob")
TEAM_DEFAULTS = {"decision_every": 10, "cell_stride": 2, "dim": 64, "heads": 4, "conv_channels": 16,
                 "attention": True}


def team_settings(model_cfg: dict) -> dict:
    """The team model's settings (configs/model/team.yaml) with their defaults."""
    return {k: model_cfg.get(k, v) for k, v in TEAM_DEFAULTS.items()}


def make_team_actor(settings: dict) -> ProbabilisticActor:
    """The goal policy: TeamActor logits -> ExclusiveCategorical -> ("agents", "goal") and its log-prob."""
    net = TeamActor(settings["dim"], settings["heads"], settings["conv_channels"], settings["cell_stride"],
                    settings["attention"])
    module = TensorDictModule(net, in_keys=ACTOR_KEYS, out_keys=[("agents", "goal_logits")])
    return ProbabilisticActor(
        module, in_keys={"logits": ("agents", "goal_logits"), "rank": ("agents", "rank")}, out_keys=[GOAL_KEY],
        distribution_class=ExclusiveCategorical, return_log_prob=True, log_prob_key=LOG_PROB_KEY,
    )


def make_team_critic(settings: dict) -> ValueOperator:
    net = TeamCritic(settings["dim"], settings["heads"], settings["conv_channels"], settings["cell_stride"],
                     settings["attention"])
    return ValueOperator(net, in_keys=CRITIC_KEYS, out_keys=["state_value"])


def make_team_env(config, num_envs: int, seed: int, settings: dict, device: str = "cpu") -> TransformedEnv:
    """The batched env whose steps are decisions (GoalActions), seeded like every other env."""
    base = UAVNavigationEnv(config, num_envs=num_envs, device=device, seed=seed)
    transform = GoalActions(base, settings["decision_every"], settings["cell_stride"])
    transform.set_seed(seed)
    return TransformedEnv(base, transform)


def team_policy(actor: ProbabilisticActor, config, settings: dict, device: str = "cpu") -> GoalPolicy:
    """The actor as a move policy of the plain env (evaluation, rendering, figures)."""
    template = UAVNavigationEnv(config, num_envs=1, device=device, seed=0)
    return GoalPolicy(actor, template, settings["decision_every"], settings["cell_stride"])


def make_ppo_loss(actor, critic, loss_cfg) -> tuple[ClipPPOLoss, GAE]:
    """ClipPPOLoss on the team advantage shared by the UAVs, and the GAE that computes it."""
    loss = ClipPPOLoss(
        actor, critic, clip_epsilon=float(loss_cfg.clip_epsilon), entropy_coeff=float(loss_cfg.entropy_coef),
        critic_coeff=float(loss_cfg.critic_coef), loss_critic_type="smooth_l1", normalize_advantage=True,
    )
    loss.set_keys(action=GOAL_KEY, sample_log_prob=LOG_PROB_KEY, advantage=("agents", "advantage"),
                  value="state_value", value_target="value_target")
    gae = GAE(gamma=float(loss_cfg.gamma), lmbda=float(loss_cfg.lmbda), value_network=critic, average_gae=False)
    return loss, gae


def share_advantage(data) -> None:
    """The team advantage [.., 1] of GAE to every UAV: ("agents", "advantage") [.., K, 1]."""
    k = data.get(("agents", "goal")).shape[-1]
    adv = data.get("advantage")
    data.set(("agents", "advantage"), adv.unsqueeze(-2).expand(*adv.shape[:-1], k, 1))


def ppo_update(loss: ClipPPOLoss, optimizer, rb: ReplayBuffer, epochs: int, max_grad_norm: float) -> dict:
    """``epochs`` passes over the batch in ``rb``; returns the mean of the logged loss terms."""
    terms: dict[str, list[float]] = {}
    for _ in range(epochs):
        for minibatch in rb:
            out = loss(minibatch)
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optimizer.zero_grad(set_to_none=True)
            total.backward()
            grad = torch.nn.utils.clip_grad_norm_(loss.parameters(), max_grad_norm)
            optimizer.step()
            for name in ("loss_objective", "loss_critic", "loss_entropy", "entropy", "clip_fraction", "kl_approx"):
                terms.setdefault(name, []).append(float(out[name]))
            terms.setdefault("grad_norm", []).append(float(grad))
    return {k: sum(v) / len(v) for k, v in terms.items()}

"""Builders for the DQN pipeline, each a few lines over a TorchRL part (design section 6)."""

from __future__ import annotations

import os
import shutil
from typing import Any, Mapping

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictPrioritizedReplayBuffer
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.modules import EGreedyModule, QValueActor

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.models import PaperQNet
from uav_torchrl.objectives import get_loss_entry, make_loss as _make_loss

# What the replay buffer keeps of each transition (observations once per scenario, not per UAV).
BUFFER_KEYS = [
    "observation",
    "state",
    ("agents", "observation"),
    ("agents", "action"),
    ("next", "observation"),
    ("next", "state"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "agents", "observation"),
    ("next", "agents", "reward"),
    ("next", "agents", "done"),
    ("next", "agents", "terminated"),
]


def make_env_config(env_cfg: Mapping[str, Any]) -> UAVEnvConfig:
    """``UAVEnvConfig.paper(**cfg.env)``; a bad field gives UAVEnvConfig's one-line ValueError."""
    return UAVEnvConfig.paper(**dict(env_cfg))


def make_env(config: UAVEnvConfig, num_envs: int, device: str = "cpu", seed: int = 0) -> TransformedEnv:
    """The batched env with an episode-return counter ("episode_reward", team reward)."""
    env = UAVNavigationEnv(config, num_envs=num_envs, device=device, seed=seed)
    return TransformedEnv(env, RewardSum(in_keys=["reward"], out_keys=["episode_reward"]))


def make_qnet(config: UAVEnvConfig, dueling: bool = False, head_hidden: int = 128) -> PaperQNet:
    size = config.num_uavs if config.observation == "rss" else config.grid_size
    return PaperQNet(
        config.num_uavs, config.num_actions, size, config.observation, dueling=dueling, head_hidden=head_hidden
    )


def make_actor(config: UAVEnvConfig, qnet: torch.nn.Module, action_spec) -> QValueActor:
    """Greedy Q-policy: writes ("agents", "action" | "action_value" | "chosen_action_value").

    action_spec: the env's unbatched full action spec (Composite with "agents" of shape [K]).
    """
    in_keys = ["observation"] if config.observation == "rss" else ["observation", ("agents", "observation")]
    module = TensorDictModule(qnet, in_keys=in_keys, out_keys=[("agents", "action_value")])
    return QValueActor(
        module,
        spec=action_spec,
        action_space="categorical",
        action_key=("agents", "action"),
        action_value_key=("agents", "action_value"),
        chosen_action_value_key=("agents", "chosen_action_value"),
    )


def make_exploration(actor, action_spec, eps_init: float, eps_end: float, annealing_frames: int):
    """Epsilon-greedy per UAV (each UAV explores independently), annealed linearly over frames."""
    egreedy = EGreedyModule(
        action_spec,
        eps_init=float(eps_init),
        eps_end=float(eps_end),
        annealing_num_steps=max(1, int(annealing_frames)),
        action_key=("agents", "action"),
    )
    return TensorDictSequential(actor, egreedy), egreedy


def make_collector(env, policy, frames_per_batch: int, total_frames: int, device: str = "cpu") -> Collector:
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        device=device,
        auto_register_policy_transforms=False,
    )


def make_buffer(
    size: int, batch_size: int, alpha: float, beta: float, on_disk: bool, scratch_dir: str | None, seed: int
) -> TensorDictPrioritizedReplayBuffer:
    """Prioritized replay (proportional, Schaul et al. 2016) on a lazy tensor or memmap storage."""
    if on_disk:
        if scratch_dir is not None:
            # the scratch files of an earlier process are stale (checkpoints dump the buffer elsewhere)
            shutil.rmtree(scratch_dir, ignore_errors=True)
            os.makedirs(scratch_dir, exist_ok=True)
        storage = LazyMemmapStorage(size, scratch_dir=scratch_dir)
    else:
        storage = LazyTensorStorage(size)
    generator = torch.Generator().manual_seed(seed)
    return TensorDictPrioritizedReplayBuffer(
        alpha=alpha,
        beta=beta,
        storage=storage,
        batch_size=batch_size,
        priority_key="td_error",
        generator=generator,
    )


def make_loss(name: str, actor, env, loss_cfg: Mapping[str, Any]):
    kwargs = {k: v for k, v in dict(loss_cfg).items() if k not in ("name", "tau")}
    return _make_loss(name, actor, env.base_env if hasattr(env, "base_env") else env, **kwargs)


def make_optimizer(name: str, params, lr: float, **kwargs: Any) -> torch.optim.Optimizer:
    if name == "adam":
        return torch.optim.Adam(params, lr=lr, **kwargs)
    if name == "sgd":  # the paper's optimiser
        return torch.optim.SGD(params, lr=lr, **kwargs)
    raise ValueError(f"unknown optimizer {name!r}; available: ['adam', 'sgd']")


def make_logger(backend: str, run_dir: str, exp_name: str, **kwargs: Any):
    """TorchRL logger: "wandb" (offline unless mode=online), "csv" or "none" (returns None)."""
    if backend == "none":
        return None
    if backend == "csv":
        from torchrl.record.loggers.csv import CSVLogger

        return CSVLogger(exp_name=exp_name, log_dir=run_dir)
    if backend == "wandb":
        from torchrl.record.loggers.wandb import WandbLogger

        os.environ.setdefault("WANDB_SILENT", "true")
        mode = kwargs.get("mode", "offline")
        return WandbLogger(
            exp_name=exp_name,
            offline=mode != "online",
            save_dir=run_dir,
            project=kwargs.get("project", "uav-torchrl"),
            group=kwargs.get("group"),
            config=kwargs.get("config"),
        )
    raise ValueError(f"unknown logger {backend!r}; available: ['wandb', 'csv', 'none']")


def loss_uses_dueling(name: str) -> bool:
    return get_loss_entry(name).dueling

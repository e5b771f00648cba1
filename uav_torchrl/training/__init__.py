"""Training: builders over TorchRL parts, the train loop, checkpoints and ``load_policy``."""

from uav_torchrl.training.builders import (
    BUFFER_KEYS,
    make_actor,
    make_buffer,
    make_collector,
    make_env,
    make_env_config,
    make_exploration,
    make_logger,
    make_loss,
    make_optimizer,
    make_qnet,
    make_update,
    worker_env_fns,
)
from uav_torchrl.training.checkpoint import load_checkpoint, load_policy, save_checkpoint
from uav_torchrl.training.hydra_configs import register_configs
from uav_torchrl.training.sweeps import find_sweep_runs, parse_overrides, sweep_name
from uav_torchrl.training.phases import resume_config
from uav_torchrl.training.train import register_loop, train, validate_config

__all__ = [
    "BUFFER_KEYS", "make_actor", "make_buffer", "make_collector", "make_env", "make_env_config",
    "make_exploration", "make_logger", "make_loss", "make_optimizer", "make_qnet",
    "make_update", "worker_env_fns",
    "load_checkpoint", "load_policy", "save_checkpoint", "register_configs", "train", "validate_config",
    "register_loop", "resume_config",
    "find_sweep_runs", "parse_overrides", "sweep_name",
]

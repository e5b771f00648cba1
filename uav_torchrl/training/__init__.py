"""Training: the one runner (runner.py) over the learners of algorithms/, its phases, configs and sweeps.

``train(cfg, run_dir)`` is the entry point of recipes/dqn_train.py and recipes/ddpg_ec3_train.py.
``load_policy`` and ``load_checkpoint`` are re-exported from policies.py and checkpoint.py.
"""

from uav_torchrl.checkpoint import load_checkpoint, save_checkpoint
from uav_torchrl.policies import load_policy
from uav_torchrl.training.hydra_configs import register_configs
from uav_torchrl.training.phases import resume_config
from uav_torchrl.training.runner import train, validate_config
from uav_torchrl.training.sweeps import find_sweep_runs, parse_overrides, sweep_name

__all__ = [
    "load_checkpoint", "load_policy", "save_checkpoint", "register_configs", "train", "validate_config",
    "resume_config", "find_sweep_runs", "parse_overrides", "sweep_name",
]

"""What recipes/dqn_train.py and recipes/ddpg_ec3_train.py share: a Hydra config in, one training run out.

``run_training(cfg)``: resume=PATH continues that run in its own folder with its saved config (only the
settings phases.RESUME_MAY_CHANGE may differ); a bad input is one line on stderr and exit code 2 before
anything is written; SIGTERM / SIGINT end with 143 / 130 after the checkpoint; the run's closing line
names its folder. ``hydra_main(config_name)`` is the recipe's whole main.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from uav_torchrl.cli import exit_on, input_errors
from uav_torchrl.training.hydra_configs import register_configs
from uav_torchrl.algorithms.base import checkpoint_dir
from uav_torchrl.training.phases import SIGNAL_EXIT_CODES, resume_config
from uav_torchrl.training.runner import train


def run_training(cfg: DictConfig) -> dict:
    """Train cfg in Hydra's run folder (or resume=PATH's); exits 2 on a bad input, 143 / 130 on a signal."""
    run_dir = fresh = HydraConfig.get().runtime.output_dir
    command_line = list(HydraConfig.get().overrides.task)
    try:
        if cfg.get("resume"):  # continue the same run in the checkpoint's folder, with its saved config
            run_dir = checkpoint_dir(cfg.resume)
            cfg = resume_config(cfg, command_line)
        metrics = train(cfg, run_dir, command_line=command_line)
    except input_errors() as exc:
        exit_on(exc)
    finally:  # on error, or when resume wrote into the checkpoint's folder, drop Hydra's folder (only .hydra/ in it)
        if os.path.isdir(fresh) and set(os.listdir(fresh)) <= {".hydra"}:
            shutil.rmtree(fresh)
    if metrics.get("interrupted"):  # checkpoint written; 143 / 130 tell the scheduler
        sys.exit(SIGNAL_EXIT_CODES.get(metrics.get("signal"), 0))
    print(f"coverage_score={metrics['coverage_score']:.4f} fairness={metrics['fairness']:.4f} "
          f"energy_m={metrics['energy_m']:.1f} episode_reward={metrics['episode_reward']:.4g} "
          f"train_time_s={metrics['train_time_s']:.0f} -> {run_dir}")
    return metrics


CONFIGS = str(Path(__file__).resolve().parents[2] / "configs")


def hydra_main(config_name: str):
    """The recipe's main of configs/<config_name>.yaml: Hydra's command line, then ``run_training``
    (run it as ``cli.run_or_exit(main)``, so Hydra's own errors are one line too)."""
    register_configs()
    return hydra.main(config_path=CONFIGS, config_name=config_name, version_base="1.3")(run_training)

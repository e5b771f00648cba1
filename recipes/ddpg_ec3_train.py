"""Train DRL-EC3 (centralised DDPG, Liu et al. JSAC 2018): ``python recipes/ddpg_ec3_train.py [overrides]``.

Examples:
    python recipes/ddpg_ec3_train.py                               # env=ec3, the JSAC scenario
    python recipes/ddpg_ec3_train.py collector.total_frames=20480 logger=csv
    python recipes/ddpg_ec3_train.py resume=outputs/ddpg_ec3_train/RUN   # continue a stopped run exactly
A SIGTERM / SIGINT writes the checkpoint and exits 143 / 130 (resume=RUN continues it).
Writes config.yaml, versions.json, checkpoint.pt, metrics.json, learning_curve.png and wandb/ into the run folder.
"""

from __future__ import annotations

import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from uav_torchrl.cli import checked_env_config, exit_on, input_errors, run_or_exit
from uav_torchrl.training import train
from uav_torchrl.training import register_configs, resume_config
from uav_torchrl.training.phases import SIGNAL_EXIT_CODES

register_configs()


@hydra.main(config_path="../configs", config_name="ddpg_ec3_train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = fresh = HydraConfig.get().runtime.output_dir
    try:
        if cfg.get("resume"):  # continue the same run in the checkpoint's folder, with its saved config
            path = cfg.resume
            run_dir = path if os.path.isdir(path) else os.path.dirname(os.path.abspath(path))
            cfg = resume_config(cfg, list(HydraConfig.get().overrides.task))
        checked_env_config(OmegaConf.to_container(cfg.env, resolve=True))  # a bad env or floor plan: refused before any file is written
        metrics = train(cfg, run_dir)
    except input_errors() as exc:
        exit_on(exc)
    finally:  # on error, or when resume wrote into the checkpoint's folder, drop Hydra's empty folder
        if os.path.isdir(fresh) and not os.listdir(fresh):
            os.rmdir(fresh)
    if metrics.get("interrupted"):  # SIGTERM / SIGINT: checkpoint written; 143 / 130 tell the scheduler
        sys.exit(SIGNAL_EXIT_CODES.get(metrics.get("signal"), 0))
    print(f"coverage_score={metrics['coverage_score']:.4f} fairness={metrics['fairness']:.4f} "
          f"energy_m={metrics['energy_m']:.1f} train_time_s={metrics['train_time_s']:.0f} -> {run_dir}")


if __name__ == "__main__":
    run_or_exit(main)

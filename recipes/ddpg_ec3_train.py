"""Train DRL-EC3 (centralised DDPG, Liu et al. JSAC 2018): ``python recipes/ddpg_ec3_train.py [overrides]``.

Examples:
    python recipes/ddpg_ec3_train.py                               # env=ec3, the JSAC scenario
    python recipes/ddpg_ec3_train.py collector.total_frames=20000 logger=csv
Writes config.yaml, checkpoint.pt, metrics.json, learning_curve.png and wandb/ into the run folder.
"""

from __future__ import annotations

import os
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from uav_torchrl.ddpg.train import train
from uav_torchrl.training import register_configs

register_configs()


@hydra.main(config_path="../configs", config_name="ddpg_ec3_train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = HydraConfig.get().runtime.output_dir
    try:
        metrics = train(cfg, run_dir)
    except ValueError as exc:
        if os.path.isdir(run_dir) and not os.listdir(run_dir):
            os.rmdir(run_dir)
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    print(f"coverage_score={metrics['coverage_score']:.4f} fairness={metrics['fairness']:.4f} "
          f"energy_m={metrics['energy_m']:.1f} train_time_s={metrics['train_time_s']:.0f} -> {run_dir}")


if __name__ == "__main__":
    main()

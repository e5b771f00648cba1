"""Train the DQN UAV navigator: ``python recipes/dqn_train.py [hydra overrides]``.

Examples:
    python recipes/dqn_train.py                                  # paper preset, full budget
    python recipes/dqn_train.py env=small collector.total_frames=100000 logger=csv
    python recipes/dqn_train.py loss=qmix env.observation=map seed=1
    python recipes/dqn_train.py resume=outputs/dqn_train/RUN   # continue a stopped run exactly (its saved config)
A SIGTERM / SIGINT writes the checkpoint and exits 143 / 130 (resume=RUN continues it).
Writes config.yaml, versions.json, checkpoint.pt, metrics.json, learning_curve.png and wandb/ into the run folder.
"""

from __future__ import annotations

import os
import shutil
import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from uav_torchrl.training import register_configs, resume_config, train
from uav_torchrl.training.phases import SIGNAL_EXIT_CODES

register_configs()


@hydra.main(config_path="../configs", config_name="dqn_train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_dir = HydraConfig.get().runtime.output_dir
    fresh = run_dir
    try:
        if cfg.get("resume"):  # continue the same run in the checkpoint's folder, with its saved config
            path = cfg.resume
            run_dir = path if os.path.isdir(path) else os.path.dirname(os.path.abspath(path))
            cfg = resume_config(cfg, list(HydraConfig.get().overrides.task))
        metrics = train(cfg, run_dir)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    finally:  # on error, or when resume wrote into the checkpoint's folder, drop Hydra's folder (only .hydra/ in it)
        if os.path.isdir(fresh) and set(os.listdir(fresh)) <= {".hydra"}:
            shutil.rmtree(fresh)
    if metrics.get("interrupted"):  # SIGTERM / SIGINT: checkpoint written; 143 / 130 tell the scheduler
        sys.exit(SIGNAL_EXIT_CODES.get(metrics.get("signal"), 0))
    print(f"coverage_score={metrics['coverage_score']:.4f} fairness={metrics['fairness']:.4f} "
          f"episode_reward={metrics['episode_reward']:.4g} train_time_s={metrics['train_time_s']:.0f} -> {run_dir}")


if __name__ == "__main__":
    main()

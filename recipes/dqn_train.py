"""Train the DQN UAV navigator: ``python recipes/dqn_train.py [hydra overrides]``.

Examples:
    python recipes/dqn_train.py                                  # paper preset, full budget
    python recipes/dqn_train.py env=small collector.total_frames=100000 logger=csv
    python recipes/dqn_train.py loss=qmix env.observation=map seed=1
    python recipes/dqn_train.py resume=outputs/dqn_train/RUN   # continue a stopped run exactly (its saved config)
A SIGTERM / SIGINT writes the checkpoint and exits 143 / 130 (resume=RUN continues it).
Writes config.yaml, versions.json, checkpoint.pt, metrics.json, learning_curve.png and wandb/ into the run folder.
"""

from uav_torchrl.cli import run_or_exit
from uav_torchrl.training.recipe import hydra_main

main = hydra_main("dqn_train")

if __name__ == "__main__":
    run_or_exit(main)

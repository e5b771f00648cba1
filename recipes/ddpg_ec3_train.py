"""Train DRL-EC3 (centralised DDPG, Liu et al. JSAC 2018): ``python recipes/ddpg_ec3_train.py [overrides]``.

Examples:
    python recipes/ddpg_ec3_train.py                               # env=ec3, the JSAC scenario
    python recipes/ddpg_ec3_train.py collector.total_frames=20480 logger=csv
    python recipes/ddpg_ec3_train.py resume=outputs/ddpg_ec3_train/RUN   # continue a stopped run exactly
A SIGTERM / SIGINT writes the checkpoint and exits 143 / 130 (resume=RUN continues it).
Writes config.yaml, versions.json, checkpoint.pt, metrics.json, learning_curve.png and wandb/ into the run folder.
"""

from uav_torchrl.cli import run_or_exit
from uav_torchrl.training.recipe import hydra_main

main = hydra_main("ddpg_ec3_train")

if __name__ == "__main__":
    run_or_exit(main)

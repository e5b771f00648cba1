# TorchRL WandbLogger; offline by default (files under <run dir>/wandb, no account needed).
backend: wandb
mode: offline            # online to sync
project: uav-torchrl
group: null
exp_name: ${loss.name}_${env.observation}_s${seed}

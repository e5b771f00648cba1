"""DRL-EC3's diagnostics (the learner is uav_torchrl/algorithms/ddpg.py, its actor models/ec3.py):
``python -m uav_torchrl.ddpg.compare CKPT`` (against random and hover on the same seeds) and
``python -m uav_torchrl.ddpg.reward_scale`` (the reward's scale in a scenario)."""

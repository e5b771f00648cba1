# The paper preset: UAVEnvConfig.paper() with no overrides (K = 32 UAVs, Nt = 128 antennas,
# 500 m x 500 m walled hall, 32 x 32 zones, 10 km/h moves every 1 s, 200-step episodes,
# the paper's literal reward alpha * SINR and the paper's rss observation).
# This group holds UAVEnvConfig field overrides only; it is consumed as
# `UAVEnvConfig.paper(**cfg.env)`. The number of parallel scenarios (num_envs) lives in the
# collector group, not here. Override any field from the command line, e.g.
#   python recipes/dqn_train.py env=paper env.observation=map +env.reward=coverage
{}

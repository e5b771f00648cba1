# python recipes/evaluate.py policies=[random,greedy,lloyd,evolutionary,frontier,milp,team] 'checkpoints={team: PATH}' seeds=5
# Runs every policy for one greedy episode on each of the same held-out seeds and writes
# evaluation.csv (one row per policy and seed), evaluation.json (mean and CI per policy and metric,
# the upper bound, the resolved config and package versions), evaluation.md and evaluation.png
# into the run folder.
defaults:
  - _env_fields@env   # every UAVEnvConfig field at its paper value, so env.<field>=... works without +
  - env: paper        # UAVEnvConfig field overrides, consumed as UAVEnvConfig.paper(**env)
  - _self_

policies: [random, greedy, lloyd, evolutionary, frontier, milp]
seeds: 5              # number of evaluation seeds ...
seed_offset: 100000   # ... seed_offset, seed_offset + 1, ...: held out from training seeds
checkpoints: {team: null, dqn: null, drl_ec3: null}  # trained policies, one path each: {team: PATH, dqn: PATH, drl_ec3: PATH} (team: recipes/dqn_train.py
                      # model=team; dqn: recipes/dqn_train.py, the paper DQN or model=navigator; drl_ec3: recipes/ddpg_ec3_train.py)
checkpoint: null      # not a key of evaluate (render_episode.py's): refused with the checkpoints= line to write
seed: null            # not a key of evaluate (seeds= counts the episodes, seed_offset= is the first seed): refused
device: cpu
num_threads: 1        # torch.set_num_threads (as in every recipe)
level: 0.95           # confidence level of the t intervals
upper_bound: true     # also compute coverage_upper_bound(config): static greedy placement (ignores flight)
upper_bound_options: {}   # e.g. {rounds: 3, link_draws: 4}
flight_bound: true    # also compute flight_upper_bound(config), the LP bound (cached per config)
flight_bound_options: {}  # e.g. {coarse_slots: 5, time_limit_s: 1800, cache_dir: outputs/cache/flight_bound}
search: 1            # team navigator checkpoints: candidates per decision scored by rollouts (1 = the network alone)
search_options: {temperature: 0.1, continuation: hold, replans: null, horizon: null, value: learned}   # uav_torchrl/search.py; continuation=greedy: the network decides again in the rollouts (replans: how often, null = always); horizon=h: rollouts stop after h decisions, then the value of the plan: learned (the checkpoint's, where it has one) or rate (the last decision's rate held)
weights: trained     # team navigator checkpoints: trained | fresh (the same network with its initial weights)
baseline_options: null    # per-baseline constructor options, e.g. {evolutionary: {generations: 120}, milp: {time_limit_s: 60}}

hydra:
  run:
    dir: outputs/evaluate/${now:%Y-%m-%d}/${now:%H-%M-%S}
  job:
    chdir: false

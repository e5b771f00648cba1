# python recipes/fig2c_trajectory.py [seeds=3] [quick=true] [checkpoints={dqn: PATH}]
# Paper Fig. 2(c), "UAV navigation performance": (a, b) the paper DQN's and the navigator's UAV
# trajectories on the floor plan (replicate 0, its first held-out episode), (c) distance of each
# UAV from its take-off point (the BS it starts above) over time, mean over UAVs, (d) the covered
# fraction of zones over time; (c) and (d) for the learned policies and the `compare` baselines,
# mean over replicates with 95 % bands.
defaults:
  - _env_fields_unset@env   # every UAVEnvConfig field, unset: env.<field>=... works without +
  - _self_
  - override hydra/job_logging: stdout

seeds: 3
episodes_per_seed: 1
train_seed_offset: 0
eval_seed_offset: 300000
quick: false
num_threads: 1
cache_dir: outputs/figures/cache

env: {}
checkpoints: {dqn: null, navigator: null, team: null, drl_ec3: null}  # trained checkpoints (path or list, one per seed) instead of training
dqn:
  overrides: []
navigator:                # the learned navigator (recipes/dqn_train.py model=navigator), one run per seed
  overrides: []          # Hydra overrides of that training (default: its shipped budget; the selected policy is drawn)
team:                     # the team navigator (recipes/dqn_train.py model=team, MAPPO over goal actions), one run per seed
  overrides: []          # Hydra overrides of that training (default: its shipped budget; the selected policy is drawn)
  search: 1             # candidates per decision scored by rollouts at test time (uav_torchrl/search.py; 1: the network alone)
  search_options: {temperature: 0.1, continuation: hold, replans: null, horizon: null, value: learned}   # as recipes/evaluate.py's (team.search_options.horizon=2 team.search_options.continuation=greedy: rollouts cut after 2 decisions)
learned: [dqn, navigator, team]    # learned policies: one trajectory panel each, and their curves
compare: [evolutionary, lloyd, frontier]   # baselines drawn next to them in the distance and coverage panels

quick_profile:
  seeds: 1
  env: {episode_steps: 30}
  compare: [lloyd]
  dqn:
    overrides: [collector.num_envs=8, collector.frames_per_batch=80, collector.total_frames=960,
                collector.learning_starts=160, optim.num_updates=2, eval.every_frames=480,
                eval.num_seeds=1, eval.final_episodes=1, checkpoint.every_frames=1000000000, buffer.size=2000]
  navigator:
    overrides: [collector.num_envs=4, collector.frames_per_batch=64, collector.total_frames=256,
                collector.learning_starts=64, optim.num_updates=2, eval.every_frames=128, eval.num_seeds=1,
                eval.final_episodes=1, checkpoint.every_frames=1000000000, buffer.size=1000, buffer.n_steps=3]
  team:
    overrides: [collector.num_envs=2, collector.frames_per_batch=60, collector.total_frames=120, eval.every_frames=120,
                eval.num_seeds=1, eval.final_episodes=1, checkpoint.every_frames=1000000000, model.dim=16,
                model.conv_channels=4, loss.minibatch_size=4]

hydra:
  run:
    dir: outputs/figures/fig2c_trajectory/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
  job:
    chdir: false

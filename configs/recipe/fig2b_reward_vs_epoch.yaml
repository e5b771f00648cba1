# python recipes/fig2b_reward_vs_epoch.py [seeds=3] [quick=true] [checkpoints={dqn: [a.pt, b.pt]}]
# Paper Fig. 2(b): accumulated reward (the return of one training episode, sum over its T slots
# of the team reward) vs epoch (one epoch = one training episode of one scenario; the collector
# runs num_envs scenarios in parallel, so the curve has a point every num_envs epochs).
# Reads the training history stored in each checkpoint: the same DQN runs as fig2a / fig2c /
# fig3a (same training overrides -> same cache entry, trained once).
defaults:
  - _env_fields_unset@env   # every UAVEnvConfig field, unset: env.<field>=... works without +
  - _self_
  - override hydra/job_logging: stdout

seeds: 3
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
learned: [dqn, navigator, team]  # whose training histories are drawn (dqn always)
paper_knee_epoch: 300    # the paper: "the curve grows slowly as the epoch is more than 300"

quick_profile:
  seeds: 1
  env: {episode_steps: 30}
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
    dir: outputs/figures/fig2b_reward_vs_epoch/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
  job:
    chdir: false

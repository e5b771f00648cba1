# python recipes/fig3a_convergence_vs_sampling.py [seeds=3] [quick=true] [checkpoints={dqn: PATH, drl_ec3: PATH}]
# Paper Fig. 3(a): convergence time vs sampling duration at 10 km/h for the DQN, frontier (TF-UAV
# stand-in), evolutionary, Lloyd and DRL-EC3 (when given or trainable). Sampling duration = the
# decision interval dt; every episode covers the same simulated horizon (horizon_s / dt decisions).
# The DQN is trained once per seed at dt = 1 s and evaluated at every dt (not retrained per dt).
# Convergence time (design section 4): simulated seconds until the covered fraction stays within
# 2 percentage points of its final level; horizon_s means "not settled within the episode".
defaults:
  - _env_fields_unset@env   # every UAVEnvConfig field, unset: env.<field>=... works without +
  - _self_
  - override hydra/job_logging: stdout

seeds: 3
episodes_per_seed: 2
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
drl_ec3:
  train: true
  # the DQN's budget (250,000 frames), as a frame budget so that the run is reproducible from its
  # seed (a wall-clock cap is not), with eval.keep_best (validation every 25,000 frames) as in the
  # JSAC scenario. The hall's slot reward is ~250x smaller than the JSAC scenario's (0.021 against
  # 5.43 under the random policy: python -m uav_torchrl.ddpg.reward_scale), so the wall penalty and
  # the reward scale keep the JSAC scenario's ratios (docs/drl_ec3.md "DRL-EC3 in the paper hall")
  overrides: [collector.total_frames=250000, eval.every_frames=25000, eval.final_episodes=2,
              env.ec3_border_penalty=0.04, loss.reward_scale=25.0]

speed_kmh: 10.0
horizon_s: 200.0
dts_s: [0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6, 1.8, 2.0]
policies: [team, navigator, dqn, frontier, evolutionary, lloyd]

quick_profile:
  seeds: 1
  episodes_per_seed: 1
  env: {episode_steps: 30}
  horizon_s: 30.0
  dts_s: [0.5, 1.0, 2.0]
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
  drl_ec3:
    train: false

hydra:
  run:
    dir: outputs/figures/fig3a_convergence_vs_sampling/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
  job:
    chdir: false

# python recipes/fig2a_coverage_vs_range.py [seeds=3] [quick=true] [checkpoints={dqn: PATH, drl_ec3: PATH}]
# Paper Fig. 2(a): coverage score vs coverage range R_c (in zone widths of 15.625 m) for the DQN,
# every baseline, DRL-EC3, the flight-aware upper bound and the static greedy placement. The DQN is trained once per seed at the
# env's default R_c = 3 zone widths (or loaded from checkpoints.dqn) and evaluated at every range;
# the baselines are rebuilt for each range (their planners use R_c).
defaults:
  - _env_fields_unset@env   # every UAVEnvConfig field, unset: env.<field>=... works without +
  - _self_
  - override hydra/job_logging: stdout

seeds: 3                 # replicates: training seed i and held-out episode seeds of replicate i
episodes_per_seed: 2     # greedy evaluation episodes per replicate and point
train_seed_offset: 0
eval_seed_offset: 300000
quick: false
replot: null             # a fig2a CSV: redraw its methods with today's flight-aware bound, evaluating nothing
num_threads: 1           # torch.set_num_threads (1 is fastest on the shared 2-core machine)
cache_dir: outputs/figures/cache   # trained checkpoints, keyed by the hash of their training config

env: {}                  # UAVEnvConfig overrides (paper preset when empty), for training and evaluation
checkpoints: {dqn: null, navigator: null, team: null, drl_ec3: null}  # trained checkpoints (path or list, one per seed) instead of training
dqn:
  overrides: []          # Hydra overrides of configs/dqn_train.yaml (default: its full paper budget)
navigator:                # the learned navigator (recipes/dqn_train.py model=navigator), one run per seed
  overrides: []          # Hydra overrides of that training (default: its shipped budget; the selected policy is drawn)
team:                     # the team navigator (recipes/dqn_train.py model=team, MAPPO over goal actions), one run per seed
  overrides: []          # Hydra overrides of that training (default: its shipped budget; the selected policy is drawn)
  search: 1             # candidates per decision scored by rollouts at test time (uav_torchrl/search.py; 1: the network alone)
  search_options: {temperature: 0.1, continuation: hold, replans: null, horizon: null, value: learned}   # as recipes/evaluate.py's (team.search_options.horizon=2 team.search_options.continuation=greedy: rollouts cut after 2 decisions)
drl_ec3:
  train: true            # train DRL-EC3 on this env when no checkpoint is given (cached)
  # the DQN's budget (250,000 frames), as a frame budget so that the run is reproducible from its
  # seed (a wall-clock cap is not), with eval.keep_best (validation every 25,000 frames) as in the
  # JSAC scenario. The hall's slot reward is ~250x smaller than the JSAC scenario's (0.021 against
  # 5.43 under the random policy: python -m uav_torchrl.ddpg.reward_scale), so the wall penalty and
  # the reward scale keep the JSAC scenario's ratios (docs/drl_ec3.md "DRL-EC3 in the paper hall")
  overrides: [collector.total_frames=250000, eval.every_frames=25000, eval.final_episodes=2,
              env.ec3_border_penalty=0.04, loss.reward_scale=25.0]

ranges_zones: [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
policies: [team, navigator, dqn, random, greedy, lloyd, evolutionary, frontier, milp]
upper_bound: true        # static greedy placement (ignores flight): a reference, not a bound
upper_bound_options: {rounds: 3, link_draws: 4}
flight_bound: true       # the flight-aware LP upper bound, cached per config under cache_dir/flight_bound
flight_bound_options: {} # e.g. {coarse_slots: 5, time_limit_s: 600}; the paper preset's 7 ranges are shipped
baseline_options:        # per-baseline constructor options
  milp: {time_limit_s: 60}

quick_profile:
  seeds: 1
  episodes_per_seed: 1
  env: {episode_steps: 30}
  ranges_zones: [1.0, 2.5, 4.0]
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
  upper_bound: false     # the static placement (~0.75, it ignores the flight) would squash the 30-slot curves (<= 0.2)
  upper_bound_options: {rounds: 1, link_draws: 1}
  baseline_options:
    milp: {time_limit_s: 5, link_draws: 1}

hydra:
  run:
    dir: outputs/figures/fig2a_coverage_vs_range/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
  job:
    chdir: false

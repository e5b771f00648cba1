# python recipes/ddpg_ec3_train.py [overrides]: DRL-EC3 (Liu et al., JSAC 2018), centralised DDPG.
# Frames = scenario-steps (one env step of one scenario of K UAVs).
defaults:
  - _env_fields@env      # every UAVEnvConfig field at its paper value, so env.<field>=... works
  - _self_
  - env: ec3             # the JSAC scenario approximation (configs/env/ec3.yaml)
  - logger: wandb        # wandb (offline), csv, none
  - override hydra/job_logging: stdout

seed: 0
device: cpu
num_threads: 1           # torch.set_num_threads: 1 on the shared 2-core machine (2 threads measured 10x slower there)
resume: null             # a checkpoint.pt (or its run folder) of a stopped run: continue it exactly (its saved config)

collector:
  num_envs: 32
  frames_per_batch: 256  # 8 env steps of the 32 scenarios per collection
  total_frames: 262144   # 16,384 updates; with eval.keep_best (docs/drl_ec3.md: the greedy coverage peaks near 180 k frames, then falls)
  learning_starts: 4096
  max_train_time_s: null # wall-clock budget: stop collecting after this many seconds (then checkpoint + final eval)

buffer:
  size: 200000
  batch_size: 256        # ours (JSAC 1024: 2.3x the time per update; see docs/drl_ec3.md)

model:
  hidden: [400, 300]     # JSAC: two hidden layers, ReLU; actor output tanh
  head: vector           # actor output per UAV: heading vector + tanh fraction (ours); "angle": tanh -> [-pi, pi]
  critic_targets: true   # the critic also reads the points the UAVs are sent to (ours; false: state + displacement)

loss:
  name: drl_ec3
  gamma: 0.95            # ours (earlier reading of JSAC: 0.9; 0.95 with actor_lr 3e-4: 0.781 vs 0.770 at the same budget)
  tau: 0.005             # ours (JSAC 0.001), with the 4x smaller batch
  loss_function: l2
  reward_scale: 0.1      # learning signal = reward_scale * mean over UAVs of ("agents", "reward") (keeps Q in ~[0, 10])

optim:                   # Adam, learning rates and L2 weight decay as in DDPG (Lillicrap et al. 2016)
  actor_lr: 3.0e-4       # ours (DDPG: 1e-4)
  critic_lr: 1.0e-3
  actor_weight_decay: 0.0
  critic_weight_decay: 1.0e-3
  num_updates: 16        # gradient steps per collected batch (16 frames per update)

exploration:             # Gaussian noise, std = sigma * (direction_std_rad, fraction_std), annealed linearly
  sigma_init: 1.0        # direction std pi: near-uniform headings at the start
  sigma_end: 0.05
  annealing_fraction: 0.8  # of the collected batches
  direction_std_rad: 3.141592653589793
  fraction_std: 0.5

checkpoint:
  every_frames: 25600

eval:
  every_frames: 25600
  num_seeds: 4
  seed_offset: 100000
  final_episodes: 10
  final_seed_offset: 200000
  keep_best: true        # the final evaluation and best_policy.pt use the weights of the best periodic evaluation (seeds 100000-100003)

hydra:
  run:
    dir: outputs/ddpg_ec3_train/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/ddpg_ec3_train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  output_subdir: null
  job:
    chdir: false

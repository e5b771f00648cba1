# @package _global_
# The navigator (models/navigator.py, docs/training.md "Navigator"): one Q-network shared by all
# UAVs over each UAV's egocentric fine view, coarse view and scalars, so one checkpoint serves any
# K and any floor plan. Selecting model=navigator also sets the learning machinery it was tuned
# with; every value below is overridable from the command line (e.g. buffer.n_steps=1).
defaults:
  - override /loss: double_dqn

model:
  name: navigator
  fine_cells: [16, 32]       # ConvNet channels over the fine view (3x3, padding 1): 15 -> 8 -> 4
  fine_strides: [2, 2]
  coarse_cells: [16]         # ConvNet channels over the coarse view: 9 -> 5
  coarse_strides: [2]
  hidden: [128]              # MLP hidden units after the concatenation
  dueling: false
  masked: true               # legal-move masks ("agents", "action_mask") in acting and in the TD target

env:
  observation: local         # fine + coarse egocentric views, per-UAV scalars
  reward: marginal           # each UAV's marginal contribution: zones only it covers this slot

loss:
  gamma: 0.99

buffer:
  n_steps: 10                # MultiStepTransform: 10-step returns
  size: 50000                # frames (scenario-steps); ~20 kB each with the views rebuilt on sample
  batch_size: 32             # frames per update: 32 x K UAV transitions (1,024 at K = 32)

collector:                   # measured budget: docs/training.md "Navigator" (recipes/bench_train.py)
  num_envs: 32
  frames_per_batch: 512      # 16 steps of 32 scenarios
  total_frames: 153600       # measured (docs/training.md "Navigator"): the greedy coverage peaks at 150-300 k frames and
                             # falls after (400 k frames: 0.281 against 0.333 at 153.6 k, seed 0); about 9 min at 290 frames/s
  learning_starts: 4096

optim:
  num_updates: 16            # per 512-frame batch: each frame is sampled about once
  lr_end: 1.0e-4             # linear decay 1e-3 -> 1e-4 over the run (3 seeds: 0.336 +- 0.020 against 0.325 +- 0.074 at a constant 1e-3)

exploration:
  annealing_fraction: 0.3

shaping:
  weight: 1.0                # potential-based shaping towards the nearest uncovered zone

curriculum:
  random_start_fraction: 0.5 # half the training resets take off anywhere, half above the BSs

eval:                        # validation: periodic greedy evaluations on seeds of their own (400000 + i) ...
  every_frames: 6400         # 24 candidates (6 on 4 seeds before; docs/training.md): the same mean over 9 seeds (0.341), a narrower spread
  num_seeds: 8
  seed_offset: 400000
  keep_best: true            # ... select the policy of the best one (best_policy.pt; the coverage peaks, then falls)
  final_episodes: 5          # test: the baselines' held-out seeds 100000-100004
  final_seed_offset: 100000
  env:
    start: above_bs          # evaluation always on the paper preset's take-off

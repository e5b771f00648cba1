# @package _global_
# The team navigator (models/team.py, envs/goals.py, algorithms/mappo.py): each UAV is given a goal, a
# target cell of the hall or "stay", flown along the zone graph's shortest path; the UAVs see each other
# (self-attention) and the hall (cross-attention to its cells) and point at their cells, decoded one
# after another (a cell taken is masked for the next UAVs, each sees the coverage its cells would add
# to the others' goals). Trained with MAPPO (loss=mappo); an optional warm start imitates a planner
# first (off: it measured lower). One checkpoint serves any K and any floor plan (docs/team.md).
defaults:
  - override /loss: mappo

model:
  name: team
  decision_every: 10       # slots per decision (the policy decides again every 10 s)
  cell_stride: 1           # target cells: every zone centre (32 x 32 = 1024 cells; 2: every 2nd row and column, 256)
  dim: 64                  # token width
  heads: 4
  conv_channels: 16        # the hall's zone map: 2 convolutions (3x3) of this width
  attention: true          # false: no self- or cross-attention (the ablation)
  repulsion: true          # false: decoding masks taken cells only (no loss of value for overlapping disks)
  gain: true               # false: no coverage gain in the decoding (the GA's placement fitness, one UAV at a time)
  gain_init: 30.0          # the gain's weight at the start (sharper: the sampled goals closer to the greedy ones)
  kept_goals: true         # each UAV's coverage gain also counts the goals that the UAVs decoded after it keep flying
  credit: marginal         # each UAV's reward: its marginal coverage (difference reward), or team (the team's, shared)

warm_start:                # imitate a planner's targets before PPO (algorithms/imitation.py)
  from_checkpoint: null    # a team checkpoint (e.g. a loss=self_improve run's checkpoint.pt) whose network MAPPO starts from (before any imitation)
  planner: greedy          # greedy: each UAV in rank order takes the cell that raises the GA's fitness most; ga: the breeder GA's; milp: the MILP planner's
  milp_time_limit_s: 20.0  # planner=milp: planning time per labelled scenario (s)
  decisions: 0             # labelled decisions (0: no warm start; measured lower, docs/team.md): e.g. 1536 = the first 3 decisions of 512 planned episodes
  epochs: 40
  batch_size: 64
  lr: 0.001

collector:
  num_envs: 16
  frames_per_batch: 3200   # scenario-slots: 16 scenarios x one 200-slot episode (20 decisions each)
  total_frames: 32000      # 10 batches (docs/team.md: the time it takes)
  learning_starts: 0

optim:
  lr: 0.0002
  max_grad_norm: 1.0

eval:                      # validation seeds (400000 + i), keep the best; test: the baselines' seeds 100000-100004
  every_frames: 16000
  num_seeds: 4
  seed_offset: 400000
  keep_best: true
  final_episodes: 5
  final_seed_offset: 100000
  env:
    start: above_bs

checkpoint:
  every_frames: 16000

logger:
  exp_name: team_${loss.name}_s${seed}   # the W&B / CSV run name: team_mappo_s0, team_goal_dqn_s0

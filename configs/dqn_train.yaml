# python recipes/dqn_train.py [overrides]: DQN for UAV navigation (Huang et al. 2020).
# Every hyperparameter is here or in a group file; frames = scenario-steps (one env step of one
# scenario of K UAVs); the paper's budget is 250,000 training examples, batch 100, lr 0.001.
defaults:
  - _env_fields@env      # every UAVEnvConfig field at its paper value, so env.<field>=... works
  - _self_
  - env: paper           # env presets: paper, small (UAVEnvConfig overrides only)
  - collector: default
  - buffer: default
  - optim: adam
  - loss: dqn            # dqn, double_dqn, dueling_dqn, vdn, qmix
  - logger: wandb        # wandb (offline), csv, none
  - model: paper         # paper (the paper's network), navigator (shared egocentric network, its learning machinery)
  - override hydra/job_logging: stdout
  - override hydra/launcher: joblib   # -m sweeps run in parallel locally; hydra/launcher=submitit_slurm on SLURM

seed: 0
device: cpu
num_threads: 1           # torch.set_num_threads (measured in docs/training.md: 1 beats 2 on 2 shared cores)
compile: false           # torch.compile of the gradient update (docs/scale.md)
resume: null             # path to a checkpoint.pt (or its run folder) to continue that run

env:
  # Training default reward (the paper preset itself keeps reward=paper). The per-UAV coverage
  # reward pays each UAV its share of the zones it covers (1/n of a zone covered by n UAVs);
  # the paper's alpha*SINR alone rewards clustering near a base station. Ablation in
  # docs/training.md. Override: env.reward=paper
  reward: coverage

shaping:                 # potential-based shaping (envs/shaping.py), discounted with loss.gamma
  weight: 0.0            # > 0: Phi = -weight * (geodesic zone moves to the nearest never-covered zone) / grid_size

curriculum:
  random_start_fraction: 0.0   # share of training resets that take off at uniform positions (evaluation: eval.env)
  fixed_plans: [paper_hall]    # env.floorplan=generated: plans mixed into the training pool ...
  fixed_plan_share: 0.0        # ... as this share of it (e.g. 0.25: a quarter of the resets fly them)

exploration:             # epsilon-greedy, independently per UAV
  eps_init: 1.0
  eps_end: 0.05
  annealing_fraction: 0.4  # of collector.total_frames

eval:
  every_frames: 50000    # periodic greedy evaluation ...
  num_seeds: 4           # ... on these many held-out seeds
  seed_offset: 100000    # eval seeds: seed_offset + i (training uses `seed`)
  final_episodes: 25     # final evaluation episodes (metrics.json); paper: 50,000 test examples = 250 x 200
  final_seed_offset: 200000
  env: {}                # UAVEnvConfig overrides of the evaluation env (default: the training env)
  keep_best: false       # true: the final evaluation (and best_policy.pt) use the weights of the best periodic evaluation

checkpoint:
  every_frames: 50000

hydra:
  run:
    dir: outputs/dqn_train/${now:%Y-%m-%d_%H-%M-%S}
  sweep:                 # a sweep's name (its W&B group) is the last part of sweep.dir (docs/scale.md)
    dir: multirun/dqn_train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  output_subdir: .hydra  # overrides.yaml per run (find_sweep_runs); the recipe writes config.yaml itself
  job:
    chdir: false

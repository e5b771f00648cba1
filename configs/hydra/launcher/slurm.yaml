# SLURM sweeps through submitit: hydra/launcher=slurm is the plugin's submitit_slurm launcher
# with this project's defaults. One SLURM job per run (a job array), each run in its own folder
# hydra.sweep.dir/hydra.sweep.subdir, submitit's logs under hydra.sweep.dir/.submitit/<job id>/.
#   python recipes/dqn_train.py -m hydra/launcher=slurm seed=0,1,2 loss=dqn,double_dqn \
#       hydra.launcher.partition=cpu hydra.launcher.timeout_min=60
#   # GPU runs: device=cuda hydra.launcher.gpus_per_node=1 hydra.launcher.partition=gpu
# Every key below is overridable as hydra.launcher.<key>=...; so are the plugin's other keys
# (comment, constraint, exclude, gres, cpus_per_gpu, gpus_per_task, mem_per_gpu, mem_per_cpu, ...:
# hydra_plugins/hydra_submitit_launcher/config.py, SlurmQueueConf). hydra/launcher=submitit_slurm
# is the plugin's config with its own defaults (no partition, 60 min, no cpus/gpus requested).
# (This file is not named submitit_slurm.yaml: a YAML file with the name of a ConfigStore schema
# is "automatically schema-matched", which Hydra deprecates with a warning on every run.)
defaults:
  - submitit_slurm
  - _self_

partition: null          # sbatch --partition (null: the cluster's default)
account: null            # sbatch --account
qos: null                # sbatch --qos
timeout_min: 60          # wall-clock limit per run; the paper budget takes ~6-10 min on 1 CPU core
cpus_per_task: 2         # num_threads (1) + collector.num_workers processes; raise with num_workers
gpus_per_node: 0         # 1 with device=cuda
mem_gb: 16               # the paper preset's replay buffer (50,000 scenario-steps) takes ~1.7 GB
nodes: 1
tasks_per_node: 1
array_parallelism: 64    # runs of the sweep that may run at once
# submitit asks SLURM for SIGUSR2 signal_delay_s before the limit; at the limit SLURM sends SIGTERM,
# on which train() finishes its batch, writes checkpoint.pt and the recipe exits 143:
# resume=<run dir> continues the run. A requeue (max_num_timeout > 0) would restart it from
# scratch, so it stays 0 (docs/scale.md: a self-requeueing sbatch script).
signal_delay_s: 120
max_num_timeout: 0
setup: null              # shell lines run before the job, e.g. ["source .venv/bin/activate"]
additional_parameters: {}  # any other sbatch option, e.g. {mail-type: END}

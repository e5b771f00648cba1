"""Shared helpers of the figure recipes (recipes/fig*.py, recipes/ablation_losses.py), by family:
``config`` (resolve, replicates, setup), ``checkpoints`` (given or trained once, each method's
policy), ``outputs`` (bands, write_outputs), ``style`` (colours, bands on axes), ``sweeps``
(sampling-duration sweeps). Every name is re-exported here: ``from uav_torchrl import figures as F``.

What every figure recipe does the same way lives here:

- ``resolve(cfg)``: ``quick=true`` merges the recipe's ``quick_profile`` block over its config
  (tiny budgets, few points, one seed) except where the command line set a value (command-line
  values win; a quick ``*.overrides`` list is put before the command line's), and prints what it
  changed; ``num_threads`` sets ``torch.set_num_threads``; ``env`` keeps only the fields set.
- ``replicates(cfg)``: one replicate per seed. Replicate i trains (or reuses) DQN number i and
  evaluates every policy on the held-out episode seeds of replicate i, so the 95 % band of a
  figure is over independent replicates of the whole pipeline (training and evaluation).
- ``dqn_checkpoints`` / ``navigator_checkpoints`` / ``team_checkpoints`` / ``ddpg_checkpoints``:
  checkpoints given on the command line are used (cycled if fewer than the seeds; a navigator's or
  team navigator's run checkpoint.pt stands for the policy that run selected); otherwise the paper
  DQN, the navigator or the team navigator (recipes/dqn_train.py's ``train``, ``model=navigator`` /
  ``model=team``; the drawn policy is the one its run selected, ``selected_policy``) or DRL-EC3
  (the same ``training.train`` with recipes/ddpg_ec3_train.py's config) is trained into a cache folder keyed by
  a hash of its resolved training config; a cached run is reused when its saved config agrees on
  every setting both configs have (so a field the training code adds later with a default does
  not invalidate it), and figures that need the same DQN train it once.
- ``learned_policies`` / ``policy_for``: the learned policies of a figure (``Learned``) and any
  method's policy with the env config it is evaluated in (the navigator in its egocentric
  observation, DRL-EC3 in its continuous mode).
- ``apply_style`` / ``SERIES`` / ``plot_band``: mean lines with 95 % t bands, one colour, marker
  and line style per method (Okabe-Ito palette, distinguishable in greyscale print).
- ``write_outputs``: ``<name>.png``, ``<name>.csv`` (the plotted numbers) and ``<name>.json``
  (resolved config, seeds, checkpoints, package versions, wall time, recipe summary); its paths,
  the command line's included, are relative to the repository (``relative_paths``) and
  ``checkpoint_sha256`` holds each named checkpoint's sha256 (``checkpoint_hashes``).
"""

from __future__ import annotations

from uav_torchrl.figures.config import (  # noqa: F401
    CONFIGS,
    ZONE_UNIT,
    base_env_config,
    command_line_overrides,
    env_overrides,
    figure_main,
    replicates,
    resolve,
    run_dir_of_hydra,
    setup,
)
from uav_torchrl.figures.checkpoints import (  # noqa: F401
    Learned,
    NAVIGATOR_INPUTS,
    _train_cached,
    cached_run,
    ddpg_checkpoints,
    dqn_checkpoints,
    ec3_config,
    ec3_fields,
    find_cached,
    history,
    learned_policies,
    load_ddpg,
    load_dqn,
    navigator_checkpoints,
    team_checkpoints,
    navigator_config,
    policy_for,
    selected_policy,
    train_ddpg,
    train_dqn,
)
from uav_torchrl.figures.outputs import (  # noqa: F401
    REPO_ROOT,
    band,
    checkpoint_hashes,
    evaluate,
    finish,
    monotone_violations,
    relative_paths,
    repo_relative,
    roughness,
    sha256_of,
    versions,
    write_csv,
    write_outputs,
)
from uav_torchrl.figures.style import (  # noqa: F401
    LINESTYLES,
    MARKERS,
    PALETTE,
    SERIES,
    apply_style,
    band_note,
    plot_band,
    series_style,
)
from uav_torchrl.figures.sweeps import (  # noqa: F401
    SWEEP_COLUMNS,
    at_sampling,
    label_sweep_axes,
    plot_sweep,
    sampling_sweep,
    sweep_rows,
    sweep_summary,
)

"""Hydra sweeps: the sweep's name (its W&B group) and the runs of a finished sweep folder.

A sweep (``python recipes/dqn_train.py -m seed=0,1,2 loss=dqn,double_dqn``) writes one folder
per run, ``hydra.sweep.dir/hydra.sweep.subdir`` (``multirun/dqn_train/<date>/<job number>``), each
with ``.hydra/overrides.yaml`` (that run's overrides, written by Hydra), ``config.yaml``,
``checkpoint.pt`` and ``metrics.json`` (written by ``train``). Figure recipes can take their
trained policies from such a folder instead of training again::

    for overrides, run_dir in find_sweep_runs("multirun/dqn_train/2026-12-14_10-00-00"):
        policy = load_policy(os.path.join(run_dir, "checkpoint.pt"), env)
        print(overrides["seed"], overrides.get("loss", "dqn"))
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Sequence

import yaml


def sweep_name() -> str | None:
    """The name of the Hydra sweep this process runs in (last part of ``hydra.sweep.dir``), else None.

    ``train`` uses it as the W&B group when ``logger.group`` is null, so every run of a sweep
    lands in one group; a single run (no ``-m``) gets no group.
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return None
    hc = HydraConfig.get()
    if hc.mode != RunMode.MULTIRUN:
        return None
    return os.path.basename(os.path.normpath(str(hc.sweep.dir)))


def parse_overrides(lines: Sequence[str]) -> dict[str, Any]:
    """Hydra override strings -> {key: value}, values typed as Hydra types them.

    ``["seed=1", "loss=double_dqn", "env.num_uavs=16", "+x=[1,2]"]`` ->
    ``{"seed": 1, "loss": "double_dqn", "env.num_uavs": 16, "x": [1, 2]}``; a deletion
    (``~key``) maps to None.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    out: dict[str, Any] = {}
    for override in OverridesParser.create().parse_overrides(list(lines)):
        out[override.key_or_group] = None if override.is_delete() else override.value()
    return out


def _natural(path: Path) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.as_posix())]


def find_sweep_runs(sweep_dir: str | os.PathLike, require: Sequence[str] = ("checkpoint.pt",)) -> list[tuple[dict[str, Any], str]]:
    """The runs of a finished sweep folder: ``[(overrides dict, run_dir), ...]``, in job order.

    A run is a folder under ``sweep_dir`` (at any depth, so ``hydra.sweep.subdir`` may be nested)
    holding ``.hydra/overrides.yaml`` and every file in ``require`` (default: ``checkpoint.pt``;
    pass ``("checkpoint.pt", "metrics.json")`` for finished runs only, ``()`` for all runs).
    Overrides are parsed by ``parse_overrides`` (``{"seed": 0, "loss": "dqn"}``). Runs missing a
    required file are skipped; a missing folder, or one with no run, raises a one-line ValueError.
    """
    root = Path(sweep_dir)
    if not root.is_dir():
        raise ValueError(f"sweep folder {str(sweep_dir)!r} does not exist")
    runs = []
    for overrides_file in sorted(root.rglob(".hydra/overrides.yaml"), key=_natural):
        run_dir = overrides_file.parent.parent
        if not all((run_dir / name).is_file() for name in require):
            continue
        with open(overrides_file) as fh:
            lines = yaml.safe_load(fh) or []
        runs.append((parse_overrides(lines), str(run_dir)))
    if not runs:
        need = ", ".join([".hydra/overrides.yaml", *require])
        raise ValueError(f"sweep folder {str(sweep_dir)!r} holds no run with {need}")
    return runs

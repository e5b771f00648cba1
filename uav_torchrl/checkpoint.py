"""Checkpoint files: atomic writes, ``torch.load(weights_only=True)``, compatibility checks (pure I/O).

A checkpoint is a plain dict of tensors, numbers, strings, lists and dicts (no pickled objects),
so it loads with ``weights_only=True``. It carries the env config (``env_config``), the resolved
run config (``cfg``), the networks, optimizer, epsilon, RNG states and the collector's state, so
that ``resume=PATH`` continues the run exactly where it stopped.
"""

from __future__ import annotations

import os
from typing import Any

import torch

FORMAT = 1
# Fields the network's shapes depend on: a checkpoint must agree on these with the env it runs in.
SHAPE_FIELDS = ("num_uavs", "num_actions", "observation", "action_mode")
# The navigator's network does not depend on num_uavs or the floor plan (its view shapes are checked too).
NAVIGATOR_FIELDS = ("num_actions", "observation", "action_mode")
# Options removed since (measured, documented, not shipped: docs/training.md "Removed options"), each
# with its default, the value it held in a run that did not use it. An old checkpoint loads without them.
REMOVED_OPTIONS = {"eval.weights": "online", "shaping.target": "never_covered", "shaping.move_cost": 0.0,
                   "time_limit": "truncated", "env.compass": False, "env.role": False}


def save_checkpoint(state: dict[str, Any], path: str) -> None:
    """torch.save to a temporary file, then os.replace: a reader never sees half a checkpoint."""
    tmp = f"{path}.tmp.{os.getpid()}"
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str) -> dict[str, Any]:
    """The checkpoint dict; a missing or foreign file gives a one-line ValueError."""
    if os.path.isdir(path):
        path = os.path.join(path, "checkpoint.pt")
    if not os.path.isfile(path):
        raise ValueError(f"checkpoint {path!r} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - report any unreadable file in one line
        raise ValueError(f"checkpoint {path!r} cannot be read: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT or "env_config" not in ckpt:
        raise ValueError(f"checkpoint {path!r} is not a uav_torchrl training checkpoint (format {FORMAT})")
    drop_removed_options(ckpt, path)
    return ckpt


def drop_removed_options(ckpt: dict[str, Any], path: str) -> None:
    """Deletes every REMOVED_OPTIONS key from ckpt["cfg"] (and the env.* ones from ckpt["env_config"])
    where it holds its default; another value (the run used the option) is a one-line ValueError."""
    for key, default in REMOVED_OPTIONS.items():
        *parents, leaf = key.split(".")
        tree = ckpt.get("cfg") or {}
        for part in parents:
            tree = tree.get(part) if isinstance(tree, dict) else None
        for place in (tree, ckpt["env_config"] if parents == ["env"] else None):
            if isinstance(place, dict) and leaf in place:
                if place[leaf] != default:
                    raise ValueError(f"checkpoint {path!r} was trained with {key}={place[leaf]!r}, an option this "
                                     f"version removed (docs/training.md, Removed options); only {default!r} loads")
                del place[leaf]


def check_compatible(ckpt_env: dict[str, Any], config, path: str, fields=SHAPE_FIELDS) -> None:
    """One-line ValueError naming the fields where the checkpoint's env config differs from ``config``
    (a UAVEnvConfig)."""
    target = config.to_dict()
    diff = [f"{k}: checkpoint {ckpt_env.get(k)!r} vs env {target[k]!r}" for k in fields if ckpt_env.get(k) != target[k]]
    if config.observation == "map" and ckpt_env.get("grid_size") != target["grid_size"]:
        diff.append(f"grid_size: checkpoint {ckpt_env.get('grid_size')!r} vs env {target['grid_size']!r}")
    if diff:
        raise ValueError(f"checkpoint {path!r} was trained on an incompatible env config ({'; '.join(diff)})")

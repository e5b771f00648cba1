"""Checkpoints: atomic writes, ``torch.load(weights_only=True)``, and ``load_policy``.

A checkpoint is a plain dict of tensors, numbers, strings, lists and dicts (no pickled objects),
so it loads with ``weights_only=True``. It carries the env config (``env_config``), the resolved
run config (``cfg``), the networks, optimizer, epsilon, RNG states and the collector's state, so
that ``resume=PATH`` continues the run exactly where it stopped.
"""

from __future__ import annotations

import os
from typing import Any

import torch
from tensordict.nn import TensorDictModule

from uav_torchrl.envs import UAVEnvConfig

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


def check_compatible(ckpt_env: dict[str, Any], config: UAVEnvConfig, path: str, fields=SHAPE_FIELDS) -> None:
    """One-line ValueError naming the first fields where the checkpoint's env config differs."""
    target = config.to_dict()
    diff = [f"{k}: checkpoint {ckpt_env.get(k)!r} vs env {target[k]!r}" for k in fields if ckpt_env.get(k) != target[k]]
    if config.observation == "map" and ckpt_env.get("grid_size") != target["grid_size"]:
        diff.append(f"grid_size: checkpoint {ckpt_env.get('grid_size')!r} vs env {target['grid_size']!r}")
    if diff:
        raise ValueError(f"checkpoint {path!r} was trained on an incompatible env config ({'; '.join(diff)})")


def load_policy(checkpoint_path: str, env, *, search: int = 1, weights: str = "trained",
                search_options: dict | None = None) -> TensorDictModule:
    """The greedy Q-policy of a training checkpoint, for ``env`` (a UAVNavigationEnv).

    The returned module reads the env's TensorDict and writes ("agents", "action") (plus
    "action_value" and "chosen_action_value"); it is in eval mode with gradients off. A
    checkpoint whose env config has another number of UAVs, actions or observation mode raises
    a one-line ValueError. A navigator checkpoint (model=navigator) loads into an env with any
    num_uavs and floorplan whose views have the shapes it was trained on. A team navigator
    checkpoint (model=team) returns a ``GoalPolicy`` that writes moves on any discrete-action env;
    for it, ``weights="fresh"`` gives the same network with its initial weights and ``search=M``
    (M > 1) per-decision search over M candidates (``uav_torchrl.search``, options in search_options).
    """
    from uav_torchrl.training.builders import make_actor, make_qnet, model_name, navigator_shapes

    ckpt = load_checkpoint(checkpoint_path)
    base = getattr(env, "base_env", env)
    config = base.config
    model_cfg = {"name": "paper", **ckpt["model_cfg"]}
    if model_cfg["name"] == "team":  # goals turned into moves inside: any K, floor plan and observation mode
        from uav_torchrl.training.ppo import load_team_policy

        return load_team_policy(ckpt, base, checkpoint_path, search=search, weights=weights, search_options=search_options)
    if search != 1 or weights != "trained" or search_options:
        raise ValueError(f"checkpoint {checkpoint_path!r}: search and weights='fresh' are options of team navigator checkpoints only")
    if model_name(model_cfg) == "navigator":
        # the shared per-UAV network: any num_uavs, any floor plan; the inputs' shapes must agree
        check_compatible(ckpt["env_config"], config, checkpoint_path, NAVIGATOR_FIELDS)
        now = navigator_shapes(base.observation_spec)
        diff = [f"{k}: checkpoint {model_cfg[k]!r} vs env {now[k]!r}" for k in now if list_or(model_cfg[k]) != list_or(now[k])]
        if diff:
            raise ValueError(f"checkpoint {checkpoint_path!r} expects other navigator inputs ({'; '.join(diff)})")
    else:
        check_compatible(ckpt["env_config"], config, checkpoint_path)
    plugin = ":" in model_name(model_cfg)  # a plug-in is rebuilt from the env's spec (it must be importable)
    qnet = make_qnet(config, dueling=model_cfg["dueling"], head_hidden=model_cfg.get("head_hidden", 128), model=model_cfg,
                     observation_spec=base.observation_spec if plugin else None)
    qnet.load_state_dict(ckpt["model"])
    qnet.eval().requires_grad_(False)
    return make_actor(config, qnet, base.full_action_spec_unbatched, model=model_cfg).to(base.device)


def list_or(value):
    return list(value) if isinstance(value, (list, tuple)) else value


def _flat(td) -> dict[str, torch.Tensor]:
    return {"/".join(k) if isinstance(k, tuple) else k: v.clone() for k, v in td.items(True, True)}


def collector_state(collector, env) -> dict[str, Any]:
    """What a single-process ``Collector`` over ``env`` (a TransformedEnv of UAVNavigationEnv) needs
    to continue exactly: its state dict, the env's simulation state, last outputs and RNG, and the
    collector's carrier TensorDict (the observation the next step acts on)."""
    base = env.base_env
    return {
        "collector": dict(collector.state_dict()),
        "env_state": {k: v.clone() for k, v in base._state.items()},
        "env_obs": {k: v.clone() for k, v in base._obs.items()},
        "env_rng": base._generator.get_state(),
        "carrier": _flat(collector._carrier),
    }


def restore_collector_state(collector, env, saved: dict[str, Any]) -> None:
    """Inverse of ``collector_state`` on a freshly built collector and env of the same run."""
    collector.load_state_dict(saved["collector"])
    base = env.base_env
    base._generator.set_state(saved["env_rng"])
    base._state = dict(saved["env_state"])
    base._obs = dict(saved["env_obs"])
    for key, value in saved["carrier"].items():
        if not key.startswith("collector/"):
            collector._carrier.set(tuple(key.split("/")), value)

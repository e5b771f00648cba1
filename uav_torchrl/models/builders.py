"""Builders of the Q-networks and their greedy actors, from a ``model`` config group (a checkpoint's
``model_cfg``): the paper's network, the navigator, or a plug-in (models/__init__.py)."""

from __future__ import annotations

from typing import Any, Mapping

import torch
from tensordict.nn import TensorDictModule
from torchrl.modules import QValueActor

from uav_torchrl.models.navigator import NavigatorQNet
from uav_torchrl.models.paper import PaperQNet
from uav_torchrl.envs import UAVEnvConfig
from uav_torchrl.plugins import import_object

MODELS = ("paper", "navigator", "team")
MASK_KEY = ("agents", "action_mask")
# What the navigator reads of each UAV: fine view, coarse view, scalars.
NAVIGATOR_KEYS = [("agents", "view"), ("agents", "view_coarse"), ("agents", "observation")]


def model_name(model: Mapping[str, Any] | None) -> str:
    """"paper", "navigator" or a plug-in's import path "pkg.module:build" (checked importable)."""
    name = "paper" if model is None else model.get("name", "paper")
    if ":" in str(name):
        import_object(name, "model.name")
        return name
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; available: {list(MODELS)} or an import path pkg.module:build")
    return name


def navigator_shapes(observation_spec) -> dict[str, Any]:
    """The input shapes the navigator is built for, read from the env's observation spec."""
    keys = observation_spec.keys(True)
    missing = [k for k in NAVIGATOR_KEYS if k not in keys]
    if missing:
        raise ValueError(f"model=navigator needs the env keys {missing} (set env.observation=local)")
    return {
        "view_shape": list(observation_spec["agents", "view"].shape[-3:]),
        "coarse_shape": list(observation_spec["agents", "view_coarse"].shape[-3:]),
        "num_scalars": int(observation_spec["agents", "observation"].shape[-1]),
    }


def make_qnet(
    config: UAVEnvConfig, dueling: bool = False, head_hidden: int = 128, *,
    model: Mapping[str, Any] | None = None, observation_spec=None,
) -> torch.nn.Module:
    """The Q-network of ``model`` (a model config group; None: the paper's network).

    navigator: its input shapes come from ``observation_spec`` (the env's) or from the model's own
    ``view_shape`` / ``coarse_shape`` / ``num_scalars`` entries (a checkpoint's model_cfg).
    A plug-in (``model.name=pkg.module:build``): ``build(config, observation_spec, model) -> nn.Module``
    (uav_torchrl/models/__init__.py).
    """
    name = model_name(model)
    if ":" in name:
        return import_object(name, "model.name")(config, observation_spec, dict(model))
    if name == "paper":
        size = config.num_uavs if config.observation == "rss" else config.grid_size
        return PaperQNet(
            config.num_uavs, config.num_actions, size, config.observation, dueling=dueling, head_hidden=head_hidden
        )
    shapes = navigator_shapes(observation_spec) if observation_spec is not None else model
    return NavigatorQNet(
        shapes["view_shape"], shapes["coarse_shape"], shapes["num_scalars"], config.num_actions,
        fine_cells=model["fine_cells"], fine_strides=model["fine_strides"],
        coarse_cells=model["coarse_cells"], coarse_strides=model["coarse_strides"],
        hidden=model["hidden"], dueling=bool(model.get("dueling", False) or dueling),
    )


def action_mask_key(model: Mapping[str, Any] | None):
    """("agents", "action_mask") when the model acts (and bootstraps) on legal moves only, else None."""
    return MASK_KEY if model_name(model) == "navigator" and model.get("masked", True) else None


def make_actor(config: UAVEnvConfig, qnet: torch.nn.Module, action_spec, model: Mapping[str, Any] | None = None) -> QValueActor:
    """Greedy Q-policy: writes ("agents", "action" | "action_value" | "chosen_action_value").

    action_spec: the env's unbatched full action spec (Composite with "agents" of shape [K]).
    With a masked navigator the greedy action (and so DQNLoss's TD-target max, which reads the
    same actor on ("next", ...)) ranges over the legal moves ("agents", "action_mask") only.
    """
    name = model_name(model)
    if ":" in name:  # a plug-in names the env keys its forward reads
        in_keys = [tuple(k) if isinstance(k, (list, tuple)) else k for k in qnet.in_keys]
    elif name == "navigator":
        in_keys = list(NAVIGATOR_KEYS)
    else:
        in_keys = ["observation"] if config.observation == "rss" else ["observation", ("agents", "observation")]
    module = TensorDictModule(qnet, in_keys=in_keys, out_keys=[("agents", "action_value")])
    return QValueActor(
        module,
        spec=action_spec,
        action_space="categorical",
        action_key=("agents", "action"),
        action_value_key=("agents", "action_value"),
        chosen_action_value_key=("agents", "chosen_action_value"),
        action_mask_key=action_mask_key(model),
    )


def model_record(model: Mapping[str, Any] | None, dueling: bool, observation_spec=None) -> dict[str, Any]:
    """The model config stored in a checkpoint (``load_policy`` rebuilds the network from it)."""
    if model_name(model) == "paper":
        return {"name": "paper", "dueling": bool(dueling), "head_hidden": int((model or {}).get("head_hidden", 128))}
    record = dict(model)
    record["dueling"] = bool(record.get("dueling", False) or dueling)
    if observation_spec is not None and model_name(model) == "navigator":
        record.update(navigator_shapes(observation_spec))
    return record

"""The DQN family's loss registry (algorithms/dqn.py): ``loss=`` picks one entry; adding a loss is one
``register_loss`` call and one YAML. (MAPPO, goal-DQN and DDPG build their TorchRL losses in their own
modules in algorithms/.)

Every entry builds a TorchRL ``LossModule`` around the Q-value actor (keys under ``"agents"``):
- ``dqn``: ``DQNLoss(delay_value=True)``, per-UAV TD target on ("agents", "reward") [B, K, 1]
  (n-step items from MultiStepTransform: discount gamma ** ("agents", "steps_to_next_obs"));
- ``double_dqn``: the same with ``double_dqn=True`` (online argmax, target evaluation);
- ``dueling_dqn``: ``DQNLoss`` on the dueling network (value + advantage streams);
- ``vdn`` / ``qmix``: ``QMixerLoss`` with ``VDNMixer`` / ``QMixer`` (state = the env's global
  "state" [B, 4K]) on the team reward "reward" [B, 1].
All use a target network (``delay_value=True``) that the learner soft-updates with ``SoftUpdate``.

A loss of one's own needs no edit here: ``loss.name=my_pkg.my_mod:build_my_loss`` (an import path,
"module:attribute") names either a ``LossEntry`` or a ``build`` function as above; the loss
group's other fields (``gamma``, ``loss_function``, ...) are its keyword arguments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from tensordict.nn import TensorDictModule
from torchrl.modules import QMixer, VDNMixer
from torchrl.objectives import DQNLoss, LossModule, ValueEstimators
from torchrl.objectives.multiagent import QMixerLoss

from uav_torchrl.plugins import import_object

__all__ = ["LOSSES", "LossEntry", "register_loss", "make_loss", "available_losses", "import_object"]

AGENT_KEYS = dict(
    action=("agents", "action"),
    action_value=("agents", "action_value"),
)


@dataclass(frozen=True)
class LossEntry:
    """build(actor, env, gamma=..., loss_function=..., **extra) -> LossModule; dueling: network variant."""

    build: Callable[..., LossModule]
    dueling: bool = False


LOSSES: dict[str, LossEntry] = {}


def register_loss(name: str, build: Callable[..., LossModule], *, dueling: bool = False) -> None:
    LOSSES[name] = LossEntry(build, dueling)


def available_losses() -> list[str]:
    return sorted(LOSSES)


def get_loss_entry(name: str) -> LossEntry:
    """The registered loss ``name``, or the plug-in at the import path "module:attribute"."""
    if name in LOSSES:
        return LOSSES[name]
    if ":" in name:
        target = import_object(name, "loss.name", LossEntry)
        return target if isinstance(target, LossEntry) else LossEntry(target)
    raise ValueError(f"unknown loss {name!r}; available: {available_losses()} or an import path pkg.module:build")


def make_loss(name: str, actor, env, **kwargs: Any) -> LossModule:
    """The registered loss ``name`` around ``actor`` for ``env`` (see module docstring)."""
    return get_loss_entry(name).build(actor, env, **kwargs)


def _dqn(actor, env, *, gamma: float, loss_function: str = "l2", double: bool = False, **_: Any) -> LossModule:
    loss = DQNLoss(
        actor,
        loss_function=loss_function,
        delay_value=True,
        double_dqn=double,
        action_space=env.full_action_spec_unbatched["agents", "action"],
    )
    loss.set_keys(
        **AGENT_KEYS,
        value=("agents", "chosen_action_value"),
        reward=("agents", "reward"),
        done=("agents", "done"),
        terminated=("agents", "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    # n-step returns (buffer.n_steps > 1): each UAV's bootstrap is discounted by gamma ** steps
    loss.value_estimator.set_keys(steps_to_next_obs=("agents", "steps_to_next_obs"))
    return loss


def _mixer(actor, env, *, gamma: float, mixer: str, loss_function: str = "l2", mixing_embed_dim: int = 32, **_: Any):
    K = env.config.num_uavs
    if mixer == "vdn":
        net = TensorDictModule(
            VDNMixer(n_agents=K, device=env.device),
            in_keys=[("agents", "chosen_action_value")],
            out_keys=["chosen_action_value"],
        )
    else:
        net = TensorDictModule(
            QMixer(state_shape=(4 * K,), mixing_embed_dim=mixing_embed_dim, n_agents=K, device=env.device),
            in_keys=[("agents", "chosen_action_value"), "state"],
            out_keys=["chosen_action_value"],
        )
    loss = QMixerLoss(
        actor,
        net,
        loss_function=loss_function,
        delay_value=True,
        action_space=env.full_action_spec_unbatched["agents", "action"],
    )
    loss.set_keys(
        **AGENT_KEYS,
        local_value=("agents", "chosen_action_value"),
        global_value="chosen_action_value",
        reward="reward",
        done="done",
        terminated="terminated",
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    return loss


register_loss("dqn", _dqn)
register_loss("double_dqn", lambda actor, env, **kw: _dqn(actor, env, **{**kw, "double": True}))
register_loss("dueling_dqn", _dqn, dueling=True)
register_loss("vdn", lambda actor, env, **kw: _mixer(actor, env, mixer="vdn", **kw))
register_loss("qmix", lambda actor, env, **kw: _mixer(actor, env, mixer="qmix", **kw))

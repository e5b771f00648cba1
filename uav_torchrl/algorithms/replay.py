"""Replay-buffer transforms of the DQN pipeline (TorchRL ``Transform``s on the buffer).

On write (``rb.extend(batch)``, the inverse pass) a collector batch [B, T] (B scenarios, T steps)
goes through, in this order:
    MultiStepTransform (n_steps > 1): n-step returns along T (TorchRL), per UAV and for the team
    FlattenTime: [B, T] -> [B * T] items, one scenario-step each, for the 1-D prioritized storage
    the env's view transform, where it has one: drops the per-UAV views (rebuilt on sample).
On sample (the forward pass) ``AgentSteps`` copies MultiStepTransform's "steps_to_next_obs" [N]
to ("agents", "steps_to_next_obs") [N, K, 1], where the TD estimator discounts each UAV's
bootstrap by gamma ** steps (fewer than n_steps at the end of an episode).
"""

from __future__ import annotations

from tensordict import TensorDictBase
from torchrl.envs import Compose, MultiStepTransform, Transform

__all__ = ["FlattenTime", "AgentSteps", "make_multistep", "replay_transforms", "AGENT_STEPS_KEY"]

AGENT_STEPS_KEY = ("agents", "steps_to_next_obs")
REWARD_KEYS = ["reward", ("agents", "reward")]
DONE_KEYS = ["done", "truncated", "terminated", ("agents", "done"), ("agents", "truncated"), ("agents", "terminated")]


class FlattenTime(Transform):
    """Inverse only: a [B, T] batch becomes B * T items (scenario-major order, as reshape(-1))."""

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict.reshape(-1)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict


class AgentSteps(Transform):
    """Forward (on sample): ("agents", "steps_to_next_obs") [N, K, 1] from "steps_to_next_obs" [N]."""

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        steps = tensordict.get("steps_to_next_obs", None)
        if steps is not None:
            n, k = tensordict.get(("agents", "action")).shape[:2]
            tensordict.set(AGENT_STEPS_KEY, steps.reshape(n, 1, 1).expand(n, k, 1))
        return tensordict

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict


def make_multistep(n_steps: int, gamma: float) -> MultiStepTransform:
    """TorchRL's MultiStepTransform over the team and per-UAV rewards; done flags left as they are."""
    return MultiStepTransform(n_steps, gamma, reward_keys=list(REWARD_KEYS), done_key="done", done_keys=list(DONE_KEYS))


def replay_transforms(n_steps: int = 1, gamma: float = 0.99, views: Transform | None = None) -> Compose:
    """The buffer's transform: see the module docstring (inverse order: multi-step, flatten, views)."""
    if not isinstance(n_steps, int) or isinstance(n_steps, bool) or n_steps < 1:
        raise ValueError(f"buffer.n_steps={n_steps!r}: must be an integer >= 1")
    parts: list[Transform] = [] if views is None else [views]
    parts.append(FlattenTime())
    if n_steps > 1:
        parts += [make_multistep(n_steps, gamma), AgentSteps()]
    return Compose(*parts)

"""Non-learning baselines and the coverage upper bound (design section 5).

``make_baseline(name, env, **options)`` builds a TorchRL policy (a ``TensorDictModuleBase`` that
reads the env's TensorDict and writes ``("agents", "action")``), batched over the env's scenarios.
Names: random, greedy, lloyd, evolutionary, frontier, milp (``time_limit_s=``, the MILP
planner of baselines/milp.py); trained policies (DRL-EC3 included) come from ``policies.load_policy``. The flight-aware
upper bound is ``flight_upper_bound(config)`` (baselines/flight_bound.py); ``coverage_upper_bound``
is the static greedy placement (it ignores the flight). A new baseline is one entry: ``register_baseline(name, factory)`` with
``factory(env, **options) -> policy``, or add it to ``BASELINES`` below. The paper's silhouette image method needs cameras this simulator does
not model and is not provided (docs/evaluation.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tensordict.nn import TensorDictModuleBase

from uav_torchrl.baselines.common import (
    ZoneGraph,
    env_zone_graph,
    los_sinr,
    navigate,
    zone_graph,
    zone_link_probability,
)
from uav_torchrl.baselines.evolutionary import EvolutionaryPolicy, evolve_targets, placement_fitness
from uav_torchrl.baselines.policies import (
    BaselinePolicy,
    FrontierPolicy,
    GreedySinrPolicy,
    LloydPolicy,
    RandomContinuousPolicy,
    RandomPolicy,
)
from uav_torchrl.baselines.flight_bound import flight_upper_bound, solve_flight_bound
from uav_torchrl.baselines.milp import MilpPolicy, plan_targets
from uav_torchrl.baselines.upper_bound import coverage_upper_bound

BASELINES: dict[str, Callable[..., TensorDictModuleBase]] = {
    "random": RandomPolicy,
    "greedy": GreedySinrPolicy,
    "lloyd": LloydPolicy,
    "evolutionary": EvolutionaryPolicy,
    "frontier": FrontierPolicy,
    "milp": MilpPolicy,
}
"""name -> factory(env, **options)."""


def register_baseline(name: str, factory: Callable[..., TensorDictModuleBase]) -> None:
    """Add a baseline under ``name`` (factory(env, **options) -> TensorDictModuleBase policy)."""
    if name in BASELINES:
        raise ValueError(f"baseline {name!r} is already registered")
    BASELINES[name] = factory


def make_baseline(name: str, env: Any, **options: Any) -> TensorDictModuleBase:
    """The baseline policy ``name`` for ``env`` (a UAVNavigationEnv); options go to its constructor."""
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; allowed: {sorted(BASELINES)}")
    return BASELINES[name](env, **options)


__all__ = [
    "BASELINES",
    "BaselinePolicy",
    "EvolutionaryPolicy",
    "FrontierPolicy",
    "GreedySinrPolicy",
    "LloydPolicy",
    "MilpPolicy",
    "RandomContinuousPolicy",
    "RandomPolicy",
    "ZoneGraph",
    "coverage_upper_bound",
    "evolve_targets",
    "flight_upper_bound",
    "los_sinr",
    "make_baseline",
    "navigate",
    "placement_fitness",
    "plan_targets",
    "register_baseline",
    "solve_flight_bound",
    "zone_graph",
    "env_zone_graph",
    "zone_link_probability",
]

"""Training-time env transforms of the navigator: potential-based shaping and a start curriculum.

PotentialShaping (Ng, Harada & Russell 1999): each UAV's reward gains gamma * Phi(s') - Phi(s)
with Phi_k(s) = -weight * d_k / G, d_k the geodesic distance in zone moves from UAV k's zone to
the nearest zone not yet covered in this episode (F_m = 0; d = 0 where there is none), G the grid
size. A potential-based term changes every policy's return by -Phi(s_0) only, so the optimal
policy stays optimal. The team reward gains the sum over UAVs.

StartCurriculum: at each reset, a fraction ``random_fraction`` of the scenarios take off at
uniform wall-free positions, the rest at the configured start (the paper's: above the BSs).
Evaluation never uses these transforms (recipes evaluate on the bare env).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import Transform

from uav_torchrl.world import zone_of
from uav_torchrl.world.geodesic import frontier_distance

__all__ = ["PotentialShaping", "StartCurriculum", "frontier_distance", "mix_plan_pool"]

POTENTIAL_KEY = ("agents", "potential")


class PotentialShaping(Transform):
    """Adds gamma * Phi(s') - Phi(s) to ("agents", "reward") and the team "reward" (module docstring).

    Reads "covered_count" [B, M] and ("agents", "position_m"); keeps Phi in ("agents", "potential").
    """

    def __init__(self, gamma: float, weight: float = 1.0):
        super().__init__()
        if not 0.0 < gamma <= 1.0:
            raise ValueError(f"shaping gamma={gamma!r}: must lie in (0, 1]")
        self.gamma, self.weight = float(gamma), float(weight)

    def _base(self):
        env = self.parent
        return getattr(env, "base_env", env)

    def table(self) -> torch.Tensor:
        """The env's geodesic zone distances: [M, M] for a fixed plan, [P, M, M] for a pool."""
        return self._base().zone_distance_table()

    def potential(self, td: TensorDictBase) -> torch.Tensor:
        """Phi [B, K, 1] of the state in td."""
        c = self._base().config
        covered = td.get("covered_count", None)
        if covered is None:
            raise ValueError("env.shaping needs the env key 'covered_count' (env.observation=local)")
        col, row = zone_of(td.get(("agents", "position_m")), c.zone_m, c.grid_size)
        d = frontier_distance(row * c.grid_size + col, covered == 0, self.table(), td.get("plan_index", None))
        return (-self.weight * d / c.grid_size)[..., None]  # [B, K, 1]

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # a partial reset keeps the other scenarios' potential: TorchRL restores their entries
        tensordict_reset.set(POTENTIAL_KEY, self.potential(tensordict_reset))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        phi_next = self.potential(next_tensordict)
        bonus = self.gamma * phi_next - tensordict.get(POTENTIAL_KEY)
        next_tensordict.set(("agents", "reward"), next_tensordict.get(("agents", "reward")) + bonus)
        next_tensordict.set("reward", next_tensordict.get("reward") + bonus.sum(-2))
        next_tensordict.set(POTENTIAL_KEY, phi_next)
        return next_tensordict

    def transform_observation_spec(self, observation_spec):
        agents = observation_spec["agents"]
        agents[POTENTIAL_KEY[1]] = Unbounded(shape=(*agents.shape, 1), device=observation_spec.device)
        return observation_spec


class StartCurriculum(Transform):
    """At each reset a ``random_fraction`` of the reset scenarios start at uniform wall-free positions."""

    def __init__(self, random_fraction: float, seed: int = 0):
        super().__init__()
        if not 0.0 <= random_fraction <= 1.0:
            raise ValueError(f"curriculum.random_start_fraction={random_fraction!r}: must lie in [0, 1]")
        self.random_fraction = float(random_fraction)
        self._generator = torch.Generator().manual_seed(int(seed))

    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        if self.random_fraction == 0.0:
            return tensordict
        base = getattr(self.parent, "base_env", self.parent)
        B, K = base.num_envs, base.config.num_uavs
        configured = base._start_positions()  # the configured start for every scenario
        u = torch.rand((B, K, 2), generator=self._generator).to(base.device)
        uniform = base._random_clear_positions(u)
        pick = (torch.rand(B, generator=self._generator) < self.random_fraction).to(base.device)
        position = torch.where(pick[:, None, None], uniform, configured)
        if tensordict is None:
            from tensordict import TensorDict

            tensordict = TensorDict({}, batch_size=base.batch_size, device=base.device)
        tensordict.set(("agents", "position_m"), position)
        return tensordict

    def _reset(self, tensordict, tensordict_reset):
        return tensordict_reset


def mix_plan_pool(env, plans: list[str], share: float) -> None:
    """Plan curriculum: replace round(share * P) plans of a floorplan="generated" env's pool of P
    plans with the named plans (cycled), e.g. ["paper_hall"], so that share of the resets fly them."""
    from uav_torchrl.world.floorplan import load_floorplan
    from uav_torchrl.world.generate import make_plan_pool

    base = getattr(env, "base_env", env)
    c = base.config
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"curriculum.fixed_plan_share={share!r}: must lie in [0, 1]")
    if getattr(base, "pool", None) is None:
        raise ValueError(f"curriculum.fixed_plans needs env.floorplan=generated (got {c.floorplan!r})")
    n = round(share * base.pool.size)
    if n == 0 or not plans:
        return
    pool = [base.pool.plan(i) for i in range(base.pool.size)]
    for i in range(n):
        pool[i] = load_floorplan(plans[i % len(plans)], c.area_m)
    seeds = tuple(-1 - i if i < n else s for i, s in enumerate(base.pool.seeds))
    base.set_plan_pool(make_plan_pool(pool, c.grid_size, c.coverage_range_m, seeds))

"""Non-learning navigation policies as TorchRL modules: random, greedy SINR ascent, Lloyd, frontier.

Each reads the env's TensorDict (batch [B]) and writes ``("agents", "action")`` [B, K]; all of them
are batched over scenarios and UAVs (the frontier planner loops over the K UAVs only to hand out
distinct targets, never over scenarios). None of them ever commands a move that touches a wall or
leaves the hall: every move is checked with the env's own crash rule before it is chosen.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from uav_torchrl.baselines.common import (
    ZoneGraph,
    descend,
    env_zone_graph,
    los_sinr,
    move_candidates,
    navigate,
    zone_link_probability,
)
from uav_torchrl.envs.uav_env import fresh_episode
from uav_torchrl.world import covered_zones

ACTION_KEY = ("agents", "action")
POSITION_KEY = ("agents", "position_m")
PLAN_KEY = "plan_index"  # [B] long, each scenario's plan, in floorplan="generated" envs


class BaselinePolicy(TensorDictModuleBase):
    """Common part: static floor-plan data from the env, reads positions, writes actions.

    With floorplan="generated" the graph is stacked over the env's pool of plans and each call
    binds it to the scenarios' plans read from ``td["plan_index"]`` (``scenario_graph``).
    """

    in_keys = [POSITION_KEY]
    out_keys = [ACTION_KEY]

    def __init__(self, env) -> None:
        super().__init__()
        self.config = env.config
        self.device = env.device
        self.graph = env_zone_graph(env)
        self.coverage = env.coverage

    def scenario_graph(self, td: TensorDictBase) -> ZoneGraph:
        """The zone graph bound to the scenarios of ``td`` (the graph itself for a fixed plan)."""
        if not self.graph.stacked:
            return self.graph
        if PLAN_KEY not in td.keys():
            raise ValueError(f"the env has one plan per scenario: the TensorDict needs {PLAN_KEY!r} [B]")
        return self.graph.for_plans(td.get(PLAN_KEY))

    def set_seed(self, seed: int) -> None:  # deterministic baselines have no randomness
        pass

    def reset(self) -> None:
        """Forget any per-episode memory (called automatically at each new episode)."""

    def act(self, td: TensorDictBase, position_m: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        position_m = td.get(POSITION_KEY)
        td.set(ACTION_KEY, self.act(td, position_m).to(torch.long))
        return td


class RandomPolicy(BaselinePolicy):
    """Uniform random actions (including hover and moves that would crash, as an untrained agent)."""

    def __init__(self, env, seed: int = 0) -> None:
        super().__init__(env)
        self.generator = torch.Generator(device=self.device)
        self.set_seed(seed)

    def set_seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    def act(self, td, position_m):
        shape = position_m.shape[:-1]
        return torch.randint(0, self.config.num_actions, shape, generator=self.generator, device=self.device)


class GreedySinrPolicy(BaselinePolicy):
    """One-step SINR ascent: each UAV takes the legal move that most raises its own SINR proxy.

    The proxy (``common.los_sinr``) uses the large-scale gain, the env's association and power
    split and the line-of-sight MRT array factor towards the others' current positions (no fading
    draw), so the look-ahead is deterministic. This is what a pure SINR reward asks for: the UAVs
    stay close to the base stations, spreading only in angle to reduce beam overlap. A move is
    taken only if it raises the proxy by at least ``min_gain_db``.
    """

    def __init__(self, env, min_gain_db: float = 0.1) -> None:
        super().__init__(env)
        self.min_gain_db = float(min_gain_db)

    def act(self, td, position_m):
        candidates, legal = move_candidates(position_m, self.config, self.scenario_graph(td).scenario_walls)  # [B, K, A, 2]
        b, k, a, _ = candidates.shape
        # configuration where UAV i alone takes action a, the others stay: [B, A, K(i), K, 2]
        base = position_m[:, None, None].expand(b, a, k, k, 2).clone()
        eye = torch.arange(k, device=position_m.device)
        base[:, :, eye, eye] = candidates.permute(0, 2, 1, 3)[:, :, :, :]
        sinr = los_sinr(base, self.config)  # [B, A, K(i), K]
        own = sinr[:, :, eye, eye].permute(0, 2, 1)  # [B, K, A]
        # a move must raise the proxy by min_gain_db, so the UAVs do not jitter around a maximum
        return descend(-10.0 * torch.log10(own.clamp_min(1e-30)), legal, self.min_gain_db)


class LloydPolicy(BaselinePolicy):
    """Lloyd / Voronoi coverage control (Cortes et al. 2004), wall-aware and link-weighted.

    Every step: each zone is assigned to the UAV with the shortest wall-free path to it (geodesic
    Voronoi cells on the zone graph); each UAV's centroid is the mean of its cell's zone centres
    weighted by the probability that a UAV there keeps its link (``zone_link_probability``, real
    radio physics, estimated once); the UAV heads for the zone of its cell nearest that centroid
    along a wall-free shortest path. Zones the start cannot reach have weight 0.
    """

    def __init__(self, env, link_draws: int = 8) -> None:
        super().__init__(env)
        self.weight = zone_link_probability(env, draws=link_draws)  # [M]

    def act(self, td, position_m):
        g = self.scenario_graph(td)
        dist = g.geodesic_m(position_m)  # [B, K, M]
        reachable = (dist < 1e8).any(-2)  # [B, M]
        owner = dist.argmin(-2)  # [B, M]
        k = position_m.shape[-2]
        cell = torch.nn.functional.one_hot(owner, k).transpose(-1, -2).bool() & reachable[:, None, :]  # [B, K, M]
        w = cell * self.weight
        mass = w.sum(-1, keepdim=True)
        centroid = (w @ g.centres_m) / mass.clamp_min(1e-9)  # [B, K, 2]
        gap = torch.linalg.vector_norm(g.centres_m - centroid[..., None, :], dim=-1)  # [B, K, M]
        gap = torch.where(cell, gap, torch.full_like(gap, float("inf")))
        target = gap.argmin(-1)  # [B, K]
        own = g.zone_index(position_m)
        target = torch.where(mass[..., 0] > 0, target, own)
        return navigate(position_m, target, g, self.config)


class FrontierPolicy(BaselinePolicy):
    """Frontier exploration with full map knowledge: the stand-in for TF-UAV (SLAM navigation).

    Memory per scenario: the zones covered at least once this episode. The frontier is the
    never-covered reachable zones next to a covered one (all never-covered zones before the first
    coverage). UAVs take turns (k = 0..K-1, batched over scenarios) to claim the frontier zone with
    the shortest wall-free path from them that lies farther than ``spacing`` coverage ranges from
    the targets already claimed (any frontier zone if none does), and fly there along a shortest
    path. When nothing is left to explore the UAVs hover where they are.
    """

    def __init__(self, env, spacing: float = 2.0) -> None:
        super().__init__(env)
        self.spacing_m = spacing * self.config.coverage_range_m
        self.visited: torch.Tensor | None = None

    def reset(self) -> None:
        self.visited = None

    def act(self, td, position_m):
        g = self.scenario_graph(td)
        b, k, _ = position_m.shape
        m = g.num_zones
        fresh = fresh_episode(td)
        if self.visited is None or self.visited.shape[0] != b:
            self.visited = torch.zeros(b, m, dtype=torch.bool, device=position_m.device)
        self.visited = self.visited & ~fresh[:, None]
        link_ok = td.get(("agents", "observation"))[..., 3] > 0.5
        covered, _ = covered_zones(position_m, link_ok, self.coverage, False, g.plan)
        self.visited = self.visited | covered
        dist = g.geodesic_m(position_m)  # [B, K, M]
        reachable = (dist < 1e8).any(-2)
        seen = torch.cat([self.visited, torch.zeros(b, 1, dtype=torch.bool, device=position_m.device)], 1)
        if g.stacked:  # each scenario's own neighbour table [B, M, 4]
            nb = g.neighbours[g.plan]
            nb = nb.clamp_min(0) + m * (nb < 0)
            next_to_seen = torch.gather(seen, 1, nb.reshape(b, -1)).reshape(b, m, 4).any(-1)
        else:
            next_to_seen = seen[:, g.neighbours.clamp_min(0) + m * (g.neighbours < 0)].any(-1)  # [B, M]
        frontier = ~self.visited & reachable & next_to_seen
        none_seen = ~self.visited.any(-1, keepdim=True)
        frontier = frontier | (none_seen & ~self.visited & reachable)
        claimed = torch.zeros(b, m, dtype=torch.bool, device=position_m.device)
        target = g.zone_index(position_m).clone()
        inf = torch.full_like(dist[:, 0], float("inf"))
        for i in range(k):
            free = frontier & ~claimed
            options = torch.where(free.any(-1, keepdim=True), free, frontier)
            d = torch.where(options, dist[:, i], inf)
            pick = d.argmin(-1)  # [B]
            has = options.any(-1)
            target[:, i] = torch.where(has, pick, target[:, i])
            near = torch.linalg.vector_norm(g.centres_m - g.centres_m[pick][:, None, :], dim=-1) <= self.spacing_m
            claimed = claimed | (near & has[:, None])
        return navigate(position_m, target, g, self.config)


class RandomContinuousPolicy(TensorDictModuleBase):
    """Uniform random continuous actions: direction ~ U[-pi, pi), fraction ~ U[0, 1] per UAV."""

    in_keys = [("agents", "position_m")]
    out_keys = [ACTION_KEY]

    def __init__(self, env, seed: int = 0) -> None:
        super().__init__()
        base = getattr(env, "base_env", env)
        self.device = base.device
        self.generator = torch.Generator(device=self.device)
        self.set_seed(seed)

    def set_seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        shape = td.get(("agents", "position_m")).shape[:-1]
        u = torch.rand((*shape, 2), generator=self.generator, device=self.device)
        td.set(ACTION_KEY, torch.stack([(2 * u[..., 0] - 1) * math.pi, u[..., 1]], -1))
        return td

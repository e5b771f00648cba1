"""The zone graph of a floor plan: neighbours, all-pairs shortest paths, and flying to a zone.

Zone centres are the nodes of a 4-neighbour graph whose edges are the segments between neighbouring
zone centres that no wall touches (``motion.crosses_walls``, the env's motion rule). ``hops[a, b]``
is the breadth-first distance between zones a and b (``all_pairs_hops``, SciPy's csgraph: the one
BFS of the package), ``UNREACHABLE`` where no wall-free path exists. A UAV at a continuous position
p in zone z is steered by the potential

    phi_t(q) = min over n in {z(q)} + open neighbours of z(q) of  hops[n, t] * zone_m + |q - c_n|,

an interpolation of the geodesic distance to the centre c_t of the target zone t: each UAV takes the
legal move (inside the hall, touching no wall) that lowers phi most, and hovers when none does
(``navigate``). ``config`` arguments are anything with UAVEnvConfig's fields (area_m, grid_size,
num_actions, step_length_m, floorplan, coverage_range_m).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

import torch

from uav_torchrl.world.coverage import CoverageTable, coverage_table, covering_mask, zone_centres_m, zone_of
from uav_torchrl.world.floorplan import load_floorplan
from uav_torchrl.world.generate import GENERATED, PlanPool
from uav_torchrl.world.geodesic import UNREACHABLE, all_pairs_hops, zone_neighbours
from uav_torchrl.world.motion import action_directions, crosses_walls

@dataclass(frozen=True)
class ZoneGraph:
    """Static per-floor-plan data of the baselines (CPU tensors; ``.to(device)`` moves them).

    centres_m [M, 2]; neighbours [M, 4] long (N, E, S, W neighbour zone or -1 if a wall or the
    boundary is in the way); hops [M, M] float breadth-first distances (UNREACHABLE where none);
    cover [M, M] bool: a UAV at the centre of zone c (with a working link) covers zone m;
    cover_window [M, O] long: the same as lists of zone indices (M = padding), O = window size.

    A stacked graph (floorplan="generated", ``env_zone_graph``) holds P plans: neighbours, hops,
    cover and cover_window gain a leading plan dim and walls_m is [P, W, 4] NaN-padded. Bind it to
    the scenarios with ``for_plans(plan_index [B])``; its methods then take inputs whose first dim
    is B and look up scenario b's plan. ``scenario_walls`` is [W, 4] or [B, W, 4] accordingly.
    """

    grid_size: int
    zone_m: float
    centres_m: torch.Tensor
    neighbours: torch.Tensor
    hops: torch.Tensor
    cover: torch.Tensor
    cover_window: torch.Tensor
    walls_m: torch.Tensor
    plan: torch.Tensor | None = None  # [B] long, each scenario's plan, for a stacked graph

    def to(self, device: torch.device | str) -> "ZoneGraph":
        return ZoneGraph(
            self.grid_size, self.zone_m, *(t.to(device) for t in (self.centres_m, self.neighbours, self.hops,
                                                                  self.cover, self.cover_window, self.walls_m)),
            None if self.plan is None else self.plan.to(device),
        )

    @property
    def stacked(self) -> bool:
        return self.hops.dim() == 3

    def for_plans(self, plan_index: torch.Tensor | None) -> "ZoneGraph":
        """This graph bound to scenarios on plans plan_index [B] (a fixed-plan graph is returned as is)."""
        if not self.stacked:
            return self
        if plan_index is None:
            raise ValueError("a stacked ZoneGraph (floorplan='generated') needs each scenario's plan_index")
        return dataclasses.replace(self, plan=plan_index)

    def index(self, zone: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Advanced index of per-plan tables for zone indices [B, ...]: (zone,) or (plan, zone)."""
        if not self.stacked:
            return (zone,)
        if self.plan is None:
            raise ValueError("a stacked ZoneGraph must be bound to scenarios first: graph.for_plans(plan_index)")
        plan = self.plan.reshape(self.plan.shape[0], *([1] * (zone.dim() - 1))).expand_as(zone)
        return (plan, zone)

    def plan_graph(self, plan: int) -> "ZoneGraph":
        """Plan ``plan``'s own (unstacked) graph of a stacked graph, its walls without the NaN padding
        (a fixed-plan graph is returned as is)."""
        if not self.stacked:
            return self
        walls = self.walls_m[plan]
        walls = walls[~torch.isnan(walls).any(-1)]
        return ZoneGraph(self.grid_size, self.zone_m, self.centres_m, self.neighbours[plan], self.hops[plan],
                         self.cover[plan], self.cover_window[plan], walls)

    @property
    def scenario_walls(self) -> torch.Tensor:
        """Walls [W, 4], or [B, W, 4] (each scenario's plan, NaN-padded) for a bound stacked graph."""
        if not self.stacked:
            return self.walls_m
        if self.plan is None:
            raise ValueError("a stacked ZoneGraph must be bound to scenarios first: graph.for_plans(plan_index)")
        return self.walls_m[self.plan]

    @property
    def num_zones(self) -> int:
        return self.grid_size**2

    def zone_index(self, position_m: torch.Tensor) -> torch.Tensor:
        """Zone index m = row * G + col of positions [..., 2] -> long [...]."""
        col, row = zone_of(position_m, self.zone_m, self.grid_size)
        return row * self.grid_size + col

    def reachable_from(self, position_m: torch.Tensor) -> torch.Tensor:
        """Zones with a wall-free path from any of the positions [..., K, 2]: bool [..., M]."""
        start = self.zone_index(position_m)  # [..., K]
        return (self.hops[self.index(start)] < UNREACHABLE).any(-2)

    def geodesic_m(self, position_m: torch.Tensor) -> torch.Tensor:
        """Approximate wall-free path length from positions [..., 2] to every zone centre: [..., M].

        min over n in {z(p)} + open neighbours of z(p) of |p - c_n| + hops[n, :] * zone_m.
        """
        z = self.zone_index(position_m)
        near = torch.cat([z[..., None], self.neighbours[self.index(z)]], -1)  # [..., 5]
        valid = near >= 0
        near_safe = near.clamp_min(0)
        offset = torch.linalg.vector_norm(position_m[..., None, :] - self.centres_m[near_safe], dim=-1)
        offset = torch.where(valid, offset, torch.full_like(offset, UNREACHABLE * self.zone_m))
        return (offset[..., None] + self.hops[self.index(near_safe)] * self.zone_m).amin(-2)

    def potential_m(self, position_m: torch.Tensor, target_zone: torch.Tensor) -> torch.Tensor:
        """phi_t(q) of the module docstring: positions [..., 2], target zones [...] long -> [...]."""
        z = self.zone_index(position_m)
        near = torch.cat([z[..., None], self.neighbours[self.index(z)]], -1)  # [..., 5]
        valid = near >= 0
        near_safe = near.clamp_min(0)
        offset = torch.linalg.vector_norm(position_m[..., None, :] - self.centres_m[near_safe], dim=-1)
        hops = self.hops[(*self.index(near_safe), target_zone[..., None].expand_as(near_safe))]
        value = torch.where(valid, offset + hops * self.zone_m, torch.full_like(offset, 2 * UNREACHABLE * self.zone_m))
        return value.amin(-1)


@lru_cache(maxsize=16)
def _zone_graph(floorplan: str, area_m: float, grid_size: int, coverage_range_m: float) -> ZoneGraph:
    walls_m = load_floorplan(floorplan, area_m, grid_size).walls_m
    table = coverage_table(walls_m, area_m, grid_size, coverage_range_m)
    return _graph_of(walls_m, area_m, grid_size, table)


def _graph_of(walls_m: torch.Tensor, area_m: float, grid_size: int, table) -> ZoneGraph:
    """The ZoneGraph of one plan: walls [W, 4], its (unstacked) CoverageTable."""
    g = grid_size
    centres = zone_centres_m(area_m, g)
    neighbours = zone_neighbours(walls_m, area_m, g)
    hops = all_pairs_hops(neighbours)
    covers, zone = covering_mask(centres[:, None, :], torch.ones(g * g, 1, dtype=torch.bool), table)
    cover = torch.zeros(g * g, g * g + 1, dtype=torch.bool)
    cover.scatter_(1, zone[:, 0], covers[:, 0])
    window = torch.where(covers[:, 0], zone[:, 0], torch.full_like(zone[:, 0], g * g))
    return ZoneGraph(g, area_m / g, centres, neighbours, hops, cover[:, : g * g].contiguous(), window, walls_m)


def zone_graph(config, device: torch.device | str = "cpu") -> ZoneGraph:
    """The (cached) ZoneGraph of a configuration's fixed floor plan, grid and coverage range."""
    c = config
    if c.floorplan == GENERATED:
        raise ValueError("zone_graph(config): floorplan='generated' has one plan per scenario; use env_zone_graph(env)")
    return _zone_graph(c.floorplan, float(c.area_m), c.grid_size, float(c.coverage_range_m)).to(device)


_POOL_GRAPHS: dict = {}  # stacked graphs of the pools in use: {(pool seeds, walls bytes): ZoneGraph}


def pool_zone_graph(pool: PlanPool) -> ZoneGraph:
    """The stacked ZoneGraph of a pool of plans (CPU; cached for the last few pools)."""
    walls = pool.walls_m.cpu()
    key = (pool.seeds, walls.numpy().tobytes())
    if key not in _POOL_GRAPHS:
        t = pool.coverage.to("cpu")
        area_m = t.zone_m * t.grid_size
        graphs = []
        for i in range(pool.size):
            w = walls[i][~torch.isnan(walls[i]).any(-1)]
            table = CoverageTable(t.grid_size, t.zone_m, t.coverage_range_m, t.offsets, t.visible[i], t.ambiguous[i], w)
            graphs.append(_graph_of(w, area_m, t.grid_size, table))
        stack = lambda name: torch.stack([getattr(gr, name) for gr in graphs])  # noqa: E731
        if len(_POOL_GRAPHS) >= 4:
            _POOL_GRAPHS.pop(next(iter(_POOL_GRAPHS)))
        _POOL_GRAPHS[key] = ZoneGraph(
            t.grid_size, t.zone_m, graphs[0].centres_m, stack("neighbours"), stack("hops"), stack("cover"),
            stack("cover_window"), walls,
        )
    return _POOL_GRAPHS[key]


def env_zone_graph(env) -> ZoneGraph:
    """The ZoneGraph of an env on its device: the fixed plan's, or the stacked graph of its pool of
    generated plans (bind it with ``for_plans(td["plan_index"])``)."""
    if getattr(env, "generated", False):
        return pool_zone_graph(env.pool).to(env.device)
    return zone_graph(env.config, env.device)


def move_candidates(position_m: torch.Tensor, config, walls_m: torch.Tensor):
    """Where every action would take every UAV and whether that move is legal.

    position_m [B, K, 2] -> (target [B, K, A, 2], legal [B, K, A] bool). Illegal = leaves the hall
    or touches a wall (exactly the env's crash rule); hovering (action 0) is always legal.
    """
    directions = action_directions(config.num_actions).to(position_m.device)
    target = position_m[..., None, :] + directions * config.step_length_m
    outside = ((target < 0.0) | (target > config.area_m)).any(-1)
    legal = ~(outside | crosses_walls(position_m[..., None, :].expand_as(target), target, walls_m))
    legal[..., 0] = True
    return target, legal


def descend(score: torch.Tensor, legal: torch.Tensor, min_gain: float = 1e-6) -> torch.Tensor:
    """Action of lowest score among legal ones; hover (0) unless a move beats hovering by min_gain.

    score, legal: [B, K, A] -> action [B, K] long.
    """
    penalty = torch.zeros_like(score)
    penalty[..., 1:] = min_gain
    masked = torch.where(legal, score + penalty, torch.full_like(score, float("inf")))
    return masked.argmin(-1)


def navigate(position_m: torch.Tensor, target_zone: torch.Tensor, graph: ZoneGraph, config) -> torch.Tensor:
    """Actions [B, K] that move each UAV along a wall-free shortest path to its target zone's centre."""
    candidates, legal = move_candidates(position_m, config, graph.scenario_walls)
    phi = graph.potential_m(candidates, target_zone[..., None].expand(legal.shape))
    return descend(phi, legal)

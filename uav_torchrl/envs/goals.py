"""Goal actions: a policy names a target cell for every UAV (or "stay"), and the UAVs fly there.

The team navigator decides where to go, not the next 2.8 m. The hall's zone grid is coarsened into
target cells (the centres of every ``cell_stride``-th zone row and column, the MILP planner's
candidate points); a goal is a cell index in [0, C) or ``C`` = stay (hover where you are). A goal is
flown along the zone graph's wall-free shortest path (``world.zone_graph.navigate``), one legal move
per slot, so no goal ever makes a UAV crash.

Two ways to use it, with one set of functions underneath:
- ``GoalActions``, a TorchRL ``Transform``: each step of the transformed env is one *decision*:
  the policy writes ("agents", "goal") [B, K], the transform flies ``decision_every`` slots of the
  base env and returns the team observation of the next decision. The decision's reward is the
  team's mean covered fraction over its slots, so the rewards of an episode add up to
  coverage_score * T / decision_every.
- ``GoalPolicy``, a policy on the plain env: it keeps its own ``TeamTracker`` from what the env
  shows each slot, asks its goal policy every ``decision_every`` slots and writes moves, so
  evaluation, rendering and figures drive it like any baseline.

The team observation (``team_observation``), all of it independent of K and of the floor plan:
- "team_map" [B, 13, G, G]: per zone, walls on its 4 sides, ever covered, F_m / T so far,
  covered in the last slot, link probability, coverage potential, UAVs in it, UAVs heading to it,
  x and y;
- "team_cells" [B, C, 3]: per target cell, the never-covered and the not-yet-covered (1 - F_m / t)
  zones a UAV there would cover, and its link probability;
- ("agents", "team_obs") [B, K, 12]: x, y, link (SINR scaled), link up, t / T, distance flown,
  decoding rank, the current goal's x and y, goal = stay, at the goal, the coverage range (zones / 10);
- ("agents", "travel") [B, K, C]: slots to fly to each cell / T (shortest path);
- ("agents", "goal_mask") [B, K, C + 1]: reachable cells, and stay (always);
- ("agents", "current_goal") [B, K] long: the goal each UAV flies now (C = stay);
- "team_window" [B, C, O] int32: the zones a UAV at each cell covers (-1 = padding), for the
  decoder's coverage gains;
- ("agents", "rank") [B, K]: a uniform draw per episode; the policy decodes the UAVs in
  this order (``models.team.ExclusiveCategorical``), which breaks the tie between UAVs that see
  the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Bounded, Categorical, Unbounded
from torchrl.envs import Transform

from uav_torchrl.envs.config import UAVEnvConfig
from uav_torchrl.envs.link_map import zone_link_probability
from uav_torchrl.world import covered_zones
from uav_torchrl.world.coverage import CoverageTable
from uav_torchrl.world.geodesic import UNREACHABLE
from uav_torchrl.world.zone_graph import ZoneGraph, env_zone_graph, navigate

GOAL_KEY = ("agents", "goal")
ACTION_KEY = ("agents", "action")
POSITION_KEY = ("agents", "position_m")
MAP_CHANNELS = 13
CELL_FEATURES = 3
UAV_FEATURES = 12
RADIUS_SCALE = 10.0  # team_obs[..., 11] = coverage range in zone widths / RADIUS_SCALE
TEAM_KEYS = ("team_map", "team_cells", ("agents", "team_obs"), ("agents", "travel"), ("agents", "goal_mask"),
             ("agents", "rank"), ("agents", "current_goal"), "team_window")


def target_zones(grid_size: int, cell_stride: int) -> torch.Tensor:
    """Zone index of every target cell: the zones of every ``cell_stride``-th row and column [C]."""
    idx = torch.arange(grid_size * grid_size)
    row, col = idx // grid_size, idx % grid_size
    keep = (row % cell_stride == cell_stride // 2) & (col % cell_stride == cell_stride // 2)
    return idx[keep]


@dataclass(frozen=True)
class GoalGrid:
    """Static data of the goals for one env: its zone graph, the target cells and per-zone constants.

    coverage: the env's CoverageTable (the coverage rule, per plan for a pool);
    cell_zone [C] long; link_prob [M]; potential [M] or [P, M] (zones covered from each zone centre,
    / the most of any zone); blocked [4, M] or [P, 4, M] (a wall or the border on the N, E, S, W side).
    """

    config: UAVEnvConfig
    cell_stride: int
    graph: ZoneGraph
    coverage: CoverageTable
    cell_zone: torch.Tensor
    link_prob: torch.Tensor
    potential: torch.Tensor
    blocked: torch.Tensor

    @property
    def num_cells(self) -> int:
        return int(self.cell_zone.numel())


def goal_grid(env, cell_stride: int = 2, link_draws: int = 8) -> GoalGrid:
    """The GoalGrid of a UAVNavigationEnv (its fixed plan, or the stacked graph of its pool)."""
    if not isinstance(cell_stride, int) or cell_stride < 1 or cell_stride > env.config.grid_size:
        raise ValueError(f"cell_stride={cell_stride!r}: must be an integer in [1, grid_size={env.config.grid_size}]")
    graph = env_zone_graph(env)
    counts = graph.cover.sum(-1).float()  # [M] or [P, M]
    potential = counts / counts.amax(-1, keepdim=True).clamp_min(1.0)
    blocked = (graph.neighbours < 0).float().transpose(-1, -2)  # [4, M] or [P, 4, M]
    link_prob = zone_link_probability(env, draws=link_draws)
    return GoalGrid(env.config, cell_stride, graph, env.coverage, target_zones(env.config.grid_size, cell_stride).to(env.device),
                    link_prob, potential, blocked)


def goal_moves(position_m: torch.Tensor, goal: torch.Tensor, grid: GoalGrid, graph: ZoneGraph) -> torch.Tensor:
    """Moves [B, K] long that fly each UAV one slot towards its goal [B, K] (C = stay: hover).

    graph: ``grid.graph`` bound to the scenarios' plans (``for_plans``)."""
    stay = goal >= grid.num_cells
    target = grid.cell_zone[goal.clamp_max(grid.num_cells - 1)]
    moves = navigate(position_m, target, graph, grid.config)
    return torch.where(stay, torch.zeros_like(moves), moves)


class TeamTracker:
    """What the team observation needs beyond one slot, kept from the slots a policy sees.

    covered_count [B, M] (F_m so far), covered_now [B, M], steps [B], goal [B, K] long (C = stay),
    rank [B, K]: the decoding order, drawn anew for each episode (a fixed order keeps the plan
    stable when the team decides again: the UAVs before a UAV choose as they did).
    """

    def __init__(self, grid: GoalGrid, num_envs: int, num_uavs: int, device, generator: torch.Generator) -> None:
        self.grid, self.generator = grid, generator
        m = grid.config.num_zones
        self.rank = torch.rand((num_envs, num_uavs), generator=generator, device=device)
        self.covered_count = torch.zeros(num_envs, m, device=device)
        self.covered_now = torch.zeros(num_envs, m, device=device)
        self.steps = torch.zeros(num_envs, device=device)
        self.goal = torch.full((num_envs, num_uavs), grid.num_cells, dtype=torch.long, device=device)

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """Forget the episodes of the scenarios in ``mask`` [B] bool (all when None)."""
        if mask is None:
            mask = torch.ones_like(self.steps, dtype=torch.bool)
        self.covered_count[mask] = 0.0
        self.covered_now[mask] = 0.0
        self.steps[mask] = 0.0
        self.goal[mask] = self.grid.num_cells
        fresh = torch.rand(self.rank.shape, generator=self.generator, device=self.rank.device)
        self.rank = torch.where(mask[:, None], fresh, self.rank)  # one decoding order per episode

    def copy_from(self, source: "TeamTracker", index: torch.Tensor) -> None:
        """Take over the records of ``source``'s scenarios ``index`` [B] long (one per scenario here)."""
        for name in ("rank", "covered_count", "covered_now", "steps", "goal"):
            setattr(self, name, getattr(source, name)[index].clone())

    def observe(self, position_m: torch.Tensor, sinr_db: torch.Tensor, plan_index: torch.Tensor | None) -> torch.Tensor:
        """Count one slot: positions [B, K, 2] and SINRs [B, K] dB after the slot's move. Returns each
        UAV's marginal contribution [B, K]: the share of the zones that it alone covers in this slot."""
        c = self.grid.config
        link_ok = sinr_db >= c.sinr_threshold_db
        covered, marginal = covered_zones(position_m, link_ok, self.grid.coverage, plan_index=plan_index, marginal=True)
        self.covered_now = covered.float()
        self.covered_count += self.covered_now
        self.steps += 1.0
        return marginal / c.num_zones


def team_observation(tracker: TeamTracker, position_m: torch.Tensor, sinr_db: torch.Tensor,
                     distance_m: torch.Tensor, plan_index: torch.Tensor | None, rank: torch.Tensor) -> dict:
    """The team observation of the module docstring, as a flat dict of tensors for the current slot."""
    grid, c = tracker.grid, tracker.grid.config
    b, k = position_m.shape[:2]
    g, m, n_cells = c.grid_size, c.num_zones, grid.num_cells
    graph = grid.graph.for_plans(plan_index)
    steps = float(c.episode_steps)
    zone = graph.zone_index(position_m)  # [B, K]
    t_frac = (tracker.steps / steps)[:, None]  # [B, 1]

    # hops from each UAV's zone to every cell: [B, K, C]
    hops = graph.hops[graph.index(zone)][..., grid.cell_zone]
    reachable = hops < 0.5 * UNREACHABLE
    travel = torch.where(reachable, hops * c.zone_m / c.step_length_m / steps, torch.full_like(hops, 2.0)).clamp_max(2.0)
    mask = torch.cat([reachable, torch.ones(b, k, 1, dtype=torch.bool, device=hops.device)], -1)

    # per-zone maps
    stacked = grid.graph.stacked
    blocked = grid.blocked[plan_index] if stacked else grid.blocked.expand(b, -1, -1)  # [B, 4, M]
    potential = grid.potential[plan_index] if stacked else grid.potential.expand(b, -1)  # [B, M]
    ever = (tracker.covered_count > 0).float()
    occupancy = torch.zeros(b, m, device=hops.device).scatter_add_(1, zone, torch.ones_like(zone, dtype=torch.float))
    goal = tracker.goal
    heading = goal < n_cells
    goal_zone = torch.where(heading, grid.cell_zone[goal.clamp_max(n_cells - 1)], zone)
    goal_count = torch.zeros(b, m, device=hops.device).scatter_add_(1, goal_zone, heading.float())
    centres = graph.centres_m / c.area_m  # [M, 2]
    team_map = torch.cat([
        blocked,
        torch.stack([ever, tracker.covered_count / steps, tracker.covered_now, grid.link_prob.expand(b, -1), potential,
                     (occupancy / 4.0).clamp_max(1.0), (goal_count / 4.0).clamp_max(1.0)], 1),
        centres.T[None].expand(b, -1, -1),
    ], 1).reshape(b, MAP_CHANNELS, g, g)

    # per-cell gains: the zones a UAV at the cell would cover that are still open
    window = graph.cover_window[graph.index(grid.cell_zone.expand(b, -1))]  # [B, C, O], M = padding
    never = torch.cat([1.0 - ever, torch.zeros(b, 1, device=hops.device)], 1)
    open_share = torch.cat([1.0 - tracker.covered_count / tracker.steps.clamp_min(1.0)[:, None],
                            torch.zeros(b, 1, device=hops.device)], 1)
    size = float(window.shape[-1])
    team_cells = torch.stack([
        torch.gather(never, 1, window.reshape(b, -1)).reshape(window.shape).sum(-1) / size,
        torch.gather(open_share, 1, window.reshape(b, -1)).reshape(window.shape).sum(-1) / size,
        grid.link_prob[grid.cell_zone].expand(b, -1),
    ], -1)

    goal_xy = graph.centres_m[goal_zone] / c.area_m
    at_goal = (goal_zone == zone) & heading
    uav = torch.stack([
        position_m[..., 0] / c.area_m, position_m[..., 1] / c.area_m,
        ((sinr_db - c.sinr_threshold_db) / 30.0).clamp(-1.0, 1.0), (sinr_db >= c.sinr_threshold_db).float(),
        t_frac.expand(b, k), distance_m / (steps * c.step_length_m), rank,
        goal_xy[..., 0], goal_xy[..., 1], (~heading).float(), at_goal.float(),
        torch.full_like(rank, c.coverage_range_m / c.zone_m / RADIUS_SCALE),
    ], -1)
    return {"team_map": team_map, "team_cells": team_cells, "agents/team_obs": uav, "agents/travel": travel,
            "agents/goal_mask": mask, "agents/rank": rank, "agents/current_goal": goal.clone(),
            "team_window": torch.where(window >= m, -1, window).to(torch.int32)}


def team_specs(config: UAVEnvConfig, num_cells: int, window: int, batch: int, device) -> dict:
    """Specs of the team observation keys (flat names as in ``team_observation``)."""
    k, g = config.num_uavs, config.grid_size
    return {
        "team_map": Unbounded(shape=(batch, MAP_CHANNELS, g, g), device=device),
        "team_cells": Unbounded(shape=(batch, num_cells, CELL_FEATURES), device=device),
        "agents/team_obs": Unbounded(shape=(batch, k, UAV_FEATURES), device=device),
        "agents/travel": Bounded(0.0, 2.0, shape=(batch, k, num_cells), device=device),
        "agents/goal_mask": Binary(num_cells + 1, shape=(batch, k, num_cells + 1), dtype=torch.bool, device=device),
        "agents/rank": Bounded(0.0, 1.0, shape=(batch, k), device=device),
        "agents/current_goal": Categorical(num_cells + 1, shape=(batch, k), dtype=torch.long, device=device),
        "team_window": Unbounded(shape=(batch, num_cells, window), dtype=torch.int32, device=device),
    }


def _key(flat: str):
    return tuple(flat.split("/")) if "/" in flat else flat


def _plan(td: TensorDictBase):
    return td.get("plan_index", None)


class GoalActions(Transform):
    """A TorchRL transform: one step of the transformed env = one decision of ``decision_every`` slots.

    The policy writes ("agents", "goal") [B, K] long in [0, C] (C = stay); every slot the transform
    turns the goals into moves (``goal_moves``) and steps the base env; the decision's "reward" [B, 1]
    (and ("agents", "reward") [B, K, 1], the same team value) is the mean covered fraction over its
    slots. The episode's last decision is terminal (the team observation holds t / T). Writes the
    team observation keys (module docstring) at reset and after every decision. The base env must be
    a discrete-action UAVNavigationEnv; ``decision_every`` should divide its episode_steps (else the
    last decision is shorter).
    """

    def __init__(self, env, decision_every: int = 10, cell_stride: int = 2, link_draws: int = 8) -> None:
        super().__init__()
        if env.config.action_mode != "discrete":
            raise ValueError(f"env.action_mode={env.config.action_mode!r}: goal actions need action_mode=discrete")
        if not isinstance(decision_every, int) or isinstance(decision_every, bool) or decision_every < 1:
            raise ValueError(f"decision_every={decision_every!r}: must be a positive integer")
        self.decision_every = decision_every
        self.grid = goal_grid(env, cell_stride, link_draws)
        self._rng = torch.Generator(device=env.device)
        self._rng.manual_seed(0)
        self.tracker = TeamTracker(self.grid, env.num_envs, env.config.num_uavs, env.device, self._rng)

    def set_seed(self, seed: int) -> None:
        self._rng.manual_seed(int(seed))

    def _write_observation(self, td: TensorDictBase) -> TensorDictBase:
        pos = td.get(POSITION_KEY)
        obs = team_observation(self.tracker, pos, td.get(("agents", "sinr_db")), td.get(("agents", "distance_m")),
                               _plan(td), self.tracker.rank)
        for name, value in obs.items():
            td.set(_key(name), value)
        return td

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        self.tracker.reset(None if mask is None else mask.reshape(-1))
        return self._write_observation(tensordict_reset)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        goal = tensordict.get(GOAL_KEY).long()
        self.tracker.goal = goal
        graph = self._graph(tensordict)
        return tensordict.set(ACTION_KEY, goal_moves(tensordict.get(POSITION_KEY), goal, self.grid, graph))

    def _graph(self, td: TensorDictBase) -> ZoneGraph:
        return self.grid.graph.for_plans(_plan(td))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        parent, plan, graph = self.parent, _plan(tensordict), self._graph(tensordict)
        coverage = next_tensordict.get("coverage").clone()
        marginal = self.tracker.observe(next_tensordict.get(POSITION_KEY), next_tensordict.get(("agents", "sinr_db")), plan)
        slots = 1
        while slots < self.decision_every and not bool(next_tensordict.get("done").any()):
            moves = goal_moves(next_tensordict.get(POSITION_KEY), self.tracker.goal, self.grid, graph)
            next_tensordict = parent._step(tensordict.set(ACTION_KEY, moves))
            marginal = marginal + self.tracker.observe(next_tensordict.get(POSITION_KEY),
                                                       next_tensordict.get(("agents", "sinr_db")), plan)
            coverage = coverage + next_tensordict.get("coverage")
            slots += 1
        next_tensordict.set("reward", coverage / slots)
        next_tensordict.set(("agents", "reward"), (marginal / slots)[..., None])
        done = next_tensordict.get("done")
        next_tensordict.set("terminated", done.clone())
        next_tensordict.set(("agents", "terminated"), next_tensordict.get(("agents", "done")).clone())
        return self._write_observation(next_tensordict)

    def transform_observation_spec(self, observation_spec):
        b = observation_spec.shape[0]
        window = self.grid.graph.cover_window.shape[-1]
        for name, spec in team_specs(self.grid.config, self.grid.num_cells, window, b, observation_spec.device).items():
            observation_spec[_key(name)] = spec
        return observation_spec

    def transform_input_spec(self, input_spec):
        action = input_spec["full_action_spec"]
        b = action.shape[0]
        k = self.grid.config.num_uavs
        del action["agents", "action"]
        action["agents", "goal"] = Categorical(self.grid.num_cells + 1, shape=(b, k), dtype=torch.long,
                                               device=action.device)
        return input_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("GoalActions flies several slots per decision: use it inside a TransformedEnv")

    def fork(self, target: "GoalActions", index: torch.Tensor) -> TensorDictBase:
        """Copy scenarios ``index`` [N] long of this decision env into the N scenarios of ``target``'s
        (same config and settings; base envs with rng="scenario", ``UAVNavigationEnv.fork``): the env's
        state and the tracker's records. Returns target's observation of the current decision."""
        if target.decision_every != self.decision_every or target.grid.num_cells != self.grid.num_cells:
            raise ValueError("fork: the target's GoalActions must have the same decision_every and cell_stride")
        index = torch.as_tensor(index, dtype=torch.long, device=self.tracker.steps.device).reshape(-1)
        td = self.parent.base_env.fork(target.parent.base_env, index)
        target.tracker.copy_from(self.tracker, index)
        return target._write_observation(td)

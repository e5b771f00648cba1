"""Warm start of the team navigator: imitate a planner's targets before reinforcement learning.

Two teachers plan a target per UAV from the take-off positions:
- "greedy" (``greedy_cells``, the default): the UAVs, in the decision's own rank order, each take
  the free cell that raises the breeder GA's placement fitness the most (flight time, coverage
  windows, link proxy). It decides the way the policy decodes, so its labels are consistent, and
  it plans in a fraction of a second;
- "ga": the breeder GA (``baselines.evolutionary.evolve_targets``), its targets snapped to the
  nearest target cell by flight distance (``planner_cells``; a cell another UAV already holds goes
  to the next nearest free one);
- "milp": the MILP planner (``baselines.milp.plan_targets``, GA warm start, ``milp_time_limit_s``
  per scenario on the scenario's own plan), snapped the same way. Stronger than the decoder's own
  rule on the paper hall (0.393 against 0.385), and slow: tens of seconds per labelled episode.
``imitation_data`` flies those goals through ``GoalActions`` and records the team observation of
the first decisions with the teacher's cell as the label; ``imitate`` fits the actor to them by
maximum likelihood under the same one-after-another decoding the policy uses (teacher forcing:
each UAV's label given the labels of the UAVs before it).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from tqdm import tqdm

from uav_torchrl.world.geodesic import UNREACHABLE
from uav_torchrl.baselines.evolutionary import evolve_targets, placement_fitness
from uav_torchrl.envs.goals import GOAL_KEY, TEAM_KEYS, GoalGrid

LABEL_KEY = ("agents", "goal_label")


@torch.no_grad()
def greedy_cells(start_m: torch.Tensor, grid: GoalGrid, rank: torch.Tensor, plan_index: torch.Tensor | None = None,
                 link_margin_db: float = 3.0) -> torch.Tensor:
    """A greedy planner in the decoder's own order: the UAVs in rank order [B, K] each take the free
    cell that raises the GA's placement fitness (``placement_fitness``: flight time, coverage windows,
    link proxy) of the UAVs placed so far the most. starts [B, K, 2] -> cells [B, K] long."""
    graph = grid.graph.for_plans(plan_index)
    b, k, _ = start_m.shape
    n = grid.num_cells
    cell_xy = graph.centres_m[grid.cell_zone]  # [C, 2]
    order = rank.argsort(-1)
    rows = torch.arange(b, device=start_m.device)
    placed = torch.empty(b, 0, 2, device=start_m.device)
    starts = torch.empty(b, 0, 2, device=start_m.device)
    taken = torch.zeros(b, n, dtype=torch.bool, device=start_m.device)
    cells = torch.empty(b, k, dtype=torch.long, device=start_m.device)
    for i in range(k):
        uav = order[:, i]
        starts = torch.cat([starts, start_m[rows, uav][:, None]], 1)  # [B, i + 1, 2]
        genes = torch.cat([placed[:, None].expand(b, n, i, 2), cell_xy[None, :, None].expand(b, n, 1, 2)], 2)
        fitness = placement_fitness(genes, starts, graph, grid.config, link_margin_db)  # [B, C]
        pick = fitness.masked_fill(taken, float("-inf")).argmax(-1)
        cells[rows, uav] = pick
        taken[rows, pick] = True
        placed = torch.cat([placed, cell_xy[pick][:, None]], 1)
    return cells


def planner_cells(target_zone: torch.Tensor, grid: GoalGrid, plan_index: torch.Tensor | None = None) -> torch.Tensor:
    """Target zones [B, K] -> distinct target cells [B, K] (nearest by zone hops, then by distance)."""
    graph = grid.graph.for_plans(plan_index)
    hops = graph.hops[graph.index(target_zone)][..., grid.cell_zone]  # [B, K, C]
    centres = graph.centres_m
    gap = torch.linalg.vector_norm(centres[target_zone][..., None, :] - centres[grid.cell_zone], dim=-1)
    cost = torch.where(hops < 0.5 * UNREACHABLE, hops * graph.zone_m + 1e-3 * gap, torch.full_like(hops, UNREACHABLE * graph.zone_m))
    b, k, _ = cost.shape
    taken = torch.zeros(b, grid.num_cells, dtype=torch.bool, device=cost.device)
    cells = torch.empty(b, k, dtype=torch.long, device=cost.device)
    for i in range(k):
        pick = cost[:, i].masked_fill(taken, float("inf")).argmin(-1)
        cells[:, i] = pick
        taken[torch.arange(b), pick] = True
    return cells


PLANNERS = ("greedy", "ga", "milp")


def milp_targets(start_m: torch.Tensor, graph, config, generator: torch.Generator, time_limit_s: float,
                 link_weight: torch.Tensor | None) -> torch.Tensor:
    """The MILP planner's target zones [B, K] long for starts [B, K, 2], one plan per scenario on
    its own plan's graph (``graph`` stacked and bound, or a fixed plan's)."""
    from uav_torchrl.baselines.milp import plan_scenario

    zones = []
    for b in range(start_m.shape[0]):
        own = (graph.plan_graph(int(graph.plan[b])) if graph.stacked else graph).to("cpu")
        targets, _ = plan_scenario(start_m[b].cpu(), own, config, generator, time_limit_s=time_limit_s,
                                   link_weight=link_weight)
        zones.append(own.zone_index(targets))
    return torch.stack(zones).to(start_m.device)


@torch.no_grad()
def imitation_data(env, num_decisions: int, generator: torch.Generator, progress: bool = False,
                   per_episode: int = 3, planner: str = "greedy", milp_time_limit_s: float = 20.0) -> TensorDict:
    """Fly a planner's goals in a TransformedEnv(UAVNavigationEnv, GoalActions) for ``num_decisions``
    decisions, the first ``per_episode`` decisions of fresh episodes (the plan at take-off, then
    keeping it): [N] TensorDict of the actor's inputs with the planner's cell (LABEL_KEY) as the label.
    planner: "greedy" (``greedy_cells`` in the decision's rank order), "ga" (the breeder GA, snapped)
    or "milp" (the MILP planner, ``milp_time_limit_s`` per scenario, snapped)."""
    if planner not in PLANNERS:
        raise ValueError(f"warm_start.planner={planner!r}: allowed values are {', '.join(PLANNERS)}")
    transform = env.transform
    grid = transform.grid
    td = env.reset()
    records, goals = [], None
    link_weight = None
    if planner == "milp":
        from uav_torchrl.envs.link_map import zone_link_probability

        link_weight = zone_link_probability(env.base_env).cpu()
    bar = tqdm(total=num_decisions, desc=f"imitation data ({planner} plans)", unit="decision", disable=not progress)
    while sum(r.batch_size[0] for r in records) < num_decisions:
        if goals is None:
            plan = td.get("plan_index", None)
            graph = grid.graph.for_plans(plan)
            start = td.get(("agents", "position_m"))
            if planner == "greedy":
                goals = greedy_cells(start, grid, td.get(("agents", "rank")), plan)
            elif planner == "ga":
                genes, _ = evolve_targets(start, graph, grid.config, generator)
                goals = planner_cells(graph.zone_index(genes), grid, plan)
            else:
                zones = milp_targets(start, graph, grid.config, generator, milp_time_limit_s, link_weight)
                goals = planner_cells(zones, grid, plan)
        td.set(GOAL_KEY, goals)
        td.set(LABEL_KEY, goals)
        records.append(td.select(*TEAM_KEYS, LABEL_KEY).clone())
        bar.update(td.batch_size[0])
        td = env.step(td)["next"]
        if bool(td.get("done").any()) or len(records) % per_episode == 0:
            td = env.reset()
            goals = None
    bar.close()
    return torch.cat(records)[:num_decisions]


def imitation_loss(actor, batch: TensorDict) -> torch.Tensor:
    """Mean negative log-likelihood per UAV of the labels under the actor's exclusive decoding."""
    dist = actor.get_dist(batch.clone(False))
    return -dist.log_prob(batch.get(LABEL_KEY)).mean()


def imitate(actor, data: TensorDict, epochs: int, batch_size: int, lr: float, generator: torch.Generator,
            progress: bool = False) -> list[float]:
    """Fit the actor to ``data`` (imitation_data) with Adam; returns the mean loss of each epoch."""
    optimizer = torch.optim.Adam(actor.parameters(), lr=lr)
    history = []
    n = data.batch_size[0]
    for _ in tqdm(range(epochs), desc="imitation (warm start)", disable=not progress):
        order = torch.randperm(n, generator=generator)
        losses = []
        for start in range(0, n, batch_size):
            loss = imitation_loss(actor, data[order[start:start + batch_size]])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(actor.parameters(), 1.0)
            optimizer.step()
            losses.append(float(loss))
        history.append(sum(losses) / len(losses))
    return history

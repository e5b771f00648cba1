"""The MILP planner: optimal target placement with simulated flights, solved with SciPy's HiGHS, flown in the env.

Model (one integer programme per episode, from the UAVs' real start positions; docs/evaluation.md):
UAVs that start in the same zone form a group g (interchangeable). For every group and candidate
target point p the flight to p is simulated with the env's motion rule (``navigate_to_points``), all
flights as one batch, giving S[g, p, m] = the slots in which that flight covers zone m (links up).
x[g, p] in {0, 1} sends a UAV of group g to p; w[m, g, p] in [0, 1] marks (g, p) as the coverer of
zone m that is counted, w <= x, sum over (g, p) of w[m, .] <= 1, so

    max  sum_m sum_(g,p) w[m, g, p] * S[g, p, m] * P_link(p) / (T * M)

is the plan's coverage score with each zone counting its longest single coverer, weighted by the
probability that a UAV at p keeps its link (``zone_link_probability``, the env's fading physics).
Each group sends all its UAVs and a point takes at most one. After a solve, every UAV whose
deterministic SINR proxy (``common.los_sinr``) at the planned placement misses the threshold by more
than ``link_margin_db`` has its (group, point) forbidden and the MILP is solved again (``rounds``);
the best plan under the link-checked score (``plan_fitness``) is then polished by local search
(one UAV to a neighbouring point at a time). The UAVs fly wall-free shortest paths to their targets'
zones, then straight to the points, and hover there.
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from uav_torchrl.baselines.common import (
    ZoneGraph,
    descend,
    los_sinr,
    move_candidates,
    navigate,
    zone_link_probability,
)
from uav_torchrl.baselines.evolutionary import evolve_targets
from uav_torchrl.baselines.policies import PLAN_KEY, BaselinePolicy, fresh_episode
from uav_torchrl.envs import UAVEnvConfig


def candidate_points(graph: ZoneGraph, config: UAVEnvConfig, points: str = "centres", stride: int = 2):
    """Where the planner may send a UAV: (points_m [P, 2], cover [P, M] bool, zone [P] long).

    "centres": the zone centres of every ``stride``-th row and column; "half": every point at a
    multiple of half a zone width strictly inside the hall and off the walls (zone centres, corners and
    edge midpoints). ``cover`` is the env's own coverage rule (``world.covering_mask``) at each point.
    """
    from uav_torchrl.world import coverage_table, covering_mask
    from uav_torchrl.world.motion import point_segment_distance_m

    g, m = graph.grid_size, graph.num_zones
    if points == "centres":
        row, col = torch.arange(m) // g, torch.arange(m) % g
        keep = (row % stride == stride // 2) & (col % stride == stride // 2)
        pts = graph.centres_m[keep]
    elif points == "half":
        h = graph.zone_m / 2
        ticks = torch.arange(1, 2 * g) * h
        yy, xx = torch.meshgrid(ticks, ticks, indexing="ij")
        pts = torch.stack([xx.reshape(-1), yy.reshape(-1)], -1)
        if graph.walls_m.shape[0]:
            pts = pts[(point_segment_distance_m(pts, graph.walls_m) > 1e-3).all(-1)]
    else:
        raise ValueError(f"points={points!r}: allowed values are 'centres' or 'half'")
    table = coverage_table(graph.walls_m, config.area_m, g, config.coverage_range_m)
    covers, zone = covering_mask(pts[:, None, :], torch.ones(pts.shape[0], 1, dtype=torch.bool), table)
    cover = torch.zeros(pts.shape[0], m + 1, dtype=torch.bool)
    cover.scatter_(1, zone[:, 0], covers[:, 0])
    return pts, cover[:, :m], graph.zone_index(pts)


@torch.no_grad()
def flight_coverage(start_m: torch.Tensor, points_m: torch.Tensor, graph: ZoneGraph, config: UAVEnvConfig) -> torch.Tensor:
    """Slots [G, P, M] in which a UAV starting at start_m[g] [G, 2] and flying (``navigate_to_points``,
    the env's motion rule) to point p covers zone m during the episode (links assumed up). All G * P
    flights are simulated as one batch."""
    from uav_torchrl.world import action_directions, coverage_table, covered_zones, move_uavs

    c = config
    g_count, p_count = start_m.shape[0], points_m.shape[0]
    table = coverage_table(graph.walls_m, c.area_m, c.grid_size, c.coverage_range_m)
    directions = action_directions(c.num_actions)
    pos = start_m[:, None].expand(g_count, p_count, 2).reshape(-1, 1, 2).clone()
    target = points_m[None].expand(g_count, p_count, 2).reshape(-1, 1, 2)
    link = torch.ones(pos.shape[0], 1, dtype=torch.bool)
    count = torch.zeros(pos.shape[0], c.num_zones)
    for _ in range(c.episode_steps):
        action = navigate_to_points(pos, target, graph, c)
        pos, _, _ = move_uavs(pos, action, directions, c.step_length_m, graph.walls_m, c.area_m)
        covered, _ = covered_zones(pos, link, table, share=False)
        count += covered
    return count.reshape(g_count, p_count, c.num_zones)


def plan_fitness(choice: torch.Tensor, group: torch.Tensor, count: torch.Tensor, points_m: torch.Tensor,
                 config: UAVEnvConfig, link_margin_db: float, chunk: int = 64) -> torch.Tensor:
    """Coverage score of plans choice [N, K] (a point per UAV): zone m earns the slots of the one UAV that
    covers it longest on its flight (count [G, P, M], UAV k in group[k]), counting only UAVs whose SINR
    proxy at the planned placement clears the threshold by link_margin_db (a lower estimate of F_m). -> [N]."""
    threshold = 10.0 ** ((config.sinr_threshold_db + link_margin_db) / 10.0)
    out = []
    for s in range(0, choice.shape[0], chunk):
        ch = choice[s : s + chunk]
        ok = los_sinr(points_m[ch], config) >= threshold  # [n, K]
        slots = count[group[None].expand_as(ch), ch]  # [n, K, M]
        slots = torch.where(ok[..., None], slots, torch.zeros_like(slots))
        out.append(slots.amax(1).mean(-1) / config.episode_steps)
    return torch.cat(out)


def polish(choice: torch.Tensor, neighbours: torch.Tensor, score, steps: int,
           deadline: float = float("inf")) -> tuple[torch.Tensor, float, int]:
    """Local search: move one UAV to a neighbouring candidate point while that raises score(choices [N, K]);
    the best move first, at most ``steps`` moves and until time.perf_counter() passes ``deadline``.
    neighbours [P, O] candidate indices (-1 = none)."""
    k = choice.shape[0]
    fit = float(score(choice[None])[0])
    moves = 0
    for _ in range(steps):
        if time.perf_counter() > deadline:
            break
        cand = neighbours[choice]  # [K, O]
        cand = torch.where(cand >= 0, cand, choice[:, None])
        o = cand.shape[1]
        trial = choice[None, None].repeat(k, o, 1)
        trial[torch.arange(k)[:, None], torch.arange(o)[None], torch.arange(k)[:, None]] = cand
        f = score(trial.reshape(k * o, k))
        best = int(f.argmax())
        if float(f[best]) <= fit + 1e-9:
            break
        fit, choice, moves = float(f[best]), trial.reshape(k * o, k)[best].clone(), moves + 1
    return choice, fit, moves


def plan_targets(
    start_m: torch.Tensor,
    graph: ZoneGraph,
    config: UAVEnvConfig,
    *,
    time_limit_s: float = 60.0,
    rounds: int = 3,
    link_margin_db: float = 3.0,
    mip_rel_gap: float = 1e-3,
    points: str = "centres",
    stride: int = 2,
    link_weight: torch.Tensor | None = None,
    polish_steps: int = 200,
    min_slots: float = 0.05,
    warm_start: torch.Tensor | None = None,
) -> tuple[torch.Tensor, dict]:
    """Target points [K, 2] for UAVs starting at start_m [K, 2] (one scenario), and solve details.

    ``time_limit_s`` bounds the whole planning: the MILP solves of all rounds together get 70 % of
    it (HiGHS returns its best plan when it runs out), the local search stops at the limit. The MILP
    counts a flight's coverage of a zone only where it lasts at least ``min_slots`` x T slots (the
    plan score and the local search count every slot). ``warm_start`` [K, 2]: another plan (target
    positions, snapped to the nearest candidate); the better of it and the MILP's plan under the
    link-checked score is polished. Details: {"fitness", "milp_fitness", "polish_moves", "rounds": [{"objective",
    "fitness", "status", "time_s", "dual_bound"}], "plan_time_s"}.
    """
    from scipy.optimize import Bounds, LinearConstraint, linear_sum_assignment, milp
    import scipy.sparse as sp

    c = config
    t_end = c.episode_steps
    m = graph.num_zones
    k = start_m.shape[0]
    begin = time.perf_counter()
    # every zone centre for polishing; the MILP sees the stride lattice (or the half-zone points)
    pts, _, pzone = candidate_points(graph, c, points, 1 if points == "centres" else stride)
    if points == "centres":
        g = graph.grid_size
        in_milp = ((pzone // g) % stride == stride // 2) & ((pzone % g) % stride == stride // 2)
    else:
        in_milp = torch.ones(pts.shape[0], dtype=torch.bool)
    p_all = pts.shape[0]
    start_zone = graph.zone_index(start_m)
    groups = sorted(set(start_zone.tolist()))
    members = [torch.nonzero(start_zone == z)[:, 0] for z in groups]
    group_of = torch.empty(k, dtype=torch.long)
    for gidx, idx in enumerate(members):
        group_of[idx] = gidx
    count = flight_coverage(torch.stack([start_m[idx].mean(0) for idx in members]), pts, graph, c)  # [G, P, M]
    path_m = torch.cdist(start_m.double(), pts.double())  # [K, P] for the assignment within a group
    weight = torch.ones(m, dtype=torch.float64) if link_weight is None else link_weight.double().cpu()
    weight_p = weight[pzone]
    spacing = float(torch.cdist(pts[:2], pts[:2])[0, 1]) if p_all > 1 else 1.0
    near = torch.cdist(pts, pts) <= 2.01 * spacing * math.sqrt(2)
    near.fill_diagonal_(False)
    omax_n = int(near.sum(1).max()) if p_all > 1 else 0
    neighbours = torch.where(near, torch.arange(p_all)[None], torch.full((1, p_all), -1)).sort(1, descending=True).values
    neighbours = neighbours[:, : max(1, omax_n)]

    def score(choice):
        return plan_fitness(choice, group_of, count, pts, c, link_margin_db)

    forbidden = torch.zeros(len(groups), p_all, dtype=torch.bool)
    best_choice, best_fit, log = None, -1.0, []
    for _ in range(max(1, rounds)):
        remaining = 0.7 * time_limit_s - (time.perf_counter() - begin)
        if remaining <= 0.5 and best_choice is not None:
            break
        allowed = (count.sum(-1) > 0) & in_milp[None] & ~forbidden & (weight_p[None] > 0)  # [G, P]
        gi, pi = torch.nonzero(allowed, as_tuple=True)
        slots = count[gi, pi]
        pair_slots = torch.where(slots >= min_slots * t_end, slots * weight_p[pi, None], 0.0).numpy()  # [pairs, M]
        gi, pi = gi.numpy(), pi.numpy()
        n_pairs = len(gi)
        wp, wm = np.nonzero(pair_slots)  # w variables: (pair, zone its flight covers)
        nw = len(wp)
        n = n_pairs + nw
        cost = np.concatenate([np.zeros(n_pairs), -pair_slots[wp, wm]]) / (t_end * m)
        sizes = np.array([len(idx) for idx in members], dtype=float)
        blocks = [  # (rows, cols, vals, lo, hi, number of rows)
            (np.concatenate([np.arange(nw)] * 2), np.concatenate([n_pairs + np.arange(nw), wp]),
             np.concatenate([np.ones(nw), -np.ones(nw)]), np.full(nw, -np.inf), np.zeros(nw), nw),  # w <= x
            (wm, n_pairs + np.arange(nw), np.ones(nw), np.full(m, -np.inf), np.ones(m), m),  # one coverer per zone
            (gi, np.arange(n_pairs), np.ones(n_pairs), sizes, sizes, len(groups)),  # every UAV gets a target
            (pi, np.arange(n_pairs), np.ones(n_pairs), np.full(p_all, -np.inf), np.ones(p_all), p_all),  # 1 per point
        ]
        rows, cols, vals, lo, hi, offset = [], [], [], [], [], 0
        for r_, c_, v_, l_, h_, nr in blocks:
            rows.append(r_ + offset)
            cols.append(c_)
            vals.append(v_)
            lo.append(l_)
            hi.append(h_)
            offset += nr
        a = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(offset, n))
        t0 = time.perf_counter()
        res = milp(cost, constraints=LinearConstraint(a, np.concatenate(lo), np.concatenate(hi)),
                   integrality=np.concatenate([np.ones(n_pairs), np.zeros(nw)]), bounds=Bounds(np.zeros(n), np.ones(n)),
                   options={"time_limit": max(1.0, remaining), "mip_rel_gap": mip_rel_gap, "disp": False})
        if res.x is None:
            log.append({"status": res.message, "time_s": time.perf_counter() - t0})
            break
        chosen = np.nonzero(res.x[:n_pairs] > 0.5)[0]
        choice = torch.empty(k, dtype=torch.long)
        for gidx, idx in enumerate(members):
            picks = pi[chosen[gi[chosen] == gidx]]
            row, col = linear_sum_assignment(path_m[idx][:, picks].numpy())  # nearest start to each pick
            choice[idx[row]] = torch.as_tensor(picks[col], dtype=torch.long)
        fit = float(score(choice[None])[0])
        log.append({"objective": float(-res.fun), "fitness": fit, "status": res.message,
                    "time_s": time.perf_counter() - t0, "dual_bound": float(-getattr(res, "mip_dual_bound", np.nan))})
        if fit > best_fit:
            best_fit, best_choice = fit, choice
        threshold = 10.0 ** ((c.sinr_threshold_db + link_margin_db) / 10.0)
        weak = los_sinr(pts[choice][None], c)[0] < threshold
        if not bool(weak.any()):
            break
        for u in torch.nonzero(weak)[:, 0].tolist():
            forbidden[groups.index(int(start_zone[u])), choice[u]] = True
    warm_fit = None
    if warm_start is not None:
        warm = torch.cdist(warm_start.float(), pts.float()).argmin(-1)  # [K] nearest candidate point
        warm_fit = float(score(warm[None])[0])
        if warm_fit > best_fit:
            best_fit, best_choice = warm_fit, warm
    if best_choice is None:
        return start_m.clone(), {"fitness": 0.0, "rounds": log, "plan_time_s": time.perf_counter() - begin}
    milp_fit = best_fit
    best_choice, best_fit, moves = polish(best_choice, neighbours, score, polish_steps, begin + time_limit_s)
    return pts[best_choice], {"fitness": best_fit, "start_fitness": milp_fit, "warm_start_fitness": warm_fit,
                              "polish_moves": moves, "rounds": log,
                              "plan_time_s": time.perf_counter() - begin}


def plan_scenario(start_m: torch.Tensor, graph: ZoneGraph, config: UAVEnvConfig, generator: torch.Generator,
                  ga_warm_start: bool = True, **options) -> tuple[torch.Tensor, dict]:
    """``plan_targets`` for one scenario (starts [K, 2], its own plan's graph on the CPU), warm-started
    by the breeder GA's placement (the evolutionary baseline's settings) unless ``ga_warm_start`` is
    False: (targets [K, 2], details)."""
    warm = None
    if ga_warm_start:
        genes, _ = evolve_targets(start_m[None], graph, config, generator)
        warm = graph.centres_m[graph.zone_index(genes[0])]
    return plan_targets(start_m, graph, config, warm_start=warm, **options)


def navigate_to_points(position_m: torch.Tensor, target_m: torch.Tensor, graph: ZoneGraph, config: UAVEnvConfig):
    """Actions [B, K] towards target points [B, K, 2]: a wall-free shortest path to the target's zone
    (``common.navigate``), then, once the UAV is within one zone of it with the target in sight,
    the legal move that brings it closest to the point (hover when none does)."""
    from uav_torchrl.world import crosses_walls

    zone = graph.zone_index(target_m)
    far = navigate(position_m, zone, graph, config)
    cand, legal = move_candidates(position_m, config, graph.scenario_walls)
    gap = (cand - target_m[..., None, :]).abs()
    dist = gap.sum(-1) if config.num_actions == 5 else torch.linalg.vector_norm(gap, dim=-1)
    near = descend(dist, legal)
    close = ((position_m - target_m).abs() <= 1.5 * graph.zone_m).all(-1)
    sight = ~crosses_walls(position_m, target_m, graph.scenario_walls)
    return torch.where(close & sight, near, far)


class MilpPolicy(BaselinePolicy):
    """Plans with ``plan_targets`` at the first slot of every episode (one MILP per fresh scenario),
    then flies each UAV along a wall-free shortest path to its target zone's centre and hovers there.

    On generated plans each scenario is planned on its own plan's graph (``ZoneGraph.plan_graph``).

    Options: time_limit_s (planning time per episode, default 60 s), rounds, link_margin_db,
    mip_rel_gap. ``last_plan`` holds the details of the last scenario planned.
    """

    def __init__(self, env, time_limit_s: float = 60.0, rounds: int = 3, link_margin_db: float = 3.0,
                 mip_rel_gap: float = 1e-3, points: str = "centres", stride: int = 2, link_draws: int = 8,
                 polish_steps: int = 200, min_slots: float = 0.05, warm_start: bool = True, seed: int = 0) -> None:
        super().__init__(env)
        if not (isinstance(time_limit_s, (int, float)) and math.isfinite(time_limit_s) and time_limit_s > 0):
            raise ValueError(f"time_limit_s={time_limit_s!r}: must be a positive number of seconds")
        self.options = {"time_limit_s": float(time_limit_s), "rounds": int(rounds),
                        "link_margin_db": float(link_margin_db), "mip_rel_gap": float(mip_rel_gap),
                        "points": points, "stride": int(stride), "polish_steps": int(polish_steps),
                        "min_slots": float(min_slots)}
        self.warm_start = bool(warm_start)
        self.generator = torch.Generator()
        self.set_seed(seed)
        # P(link) of a UAV at each zone centre with the others spread out (the env's real physics)
        self.options["link_weight"] = zone_link_probability(env, draws=link_draws).cpu() if link_draws > 0 else None
        self.cpu_graph = self.graph.to("cpu")
        self.targets: torch.Tensor | None = None
        self.last_plan: dict | None = None
        self.plans: list[dict] = []  # the details of every plan made, in order
        c = self.config
        print(f"MILP planner: one plan per episode for {c.num_uavs} UAVs over {c.grid_size ** 2} zones, up to "
              f"time_limit_s={self.options['time_limit_s']:g} s each (HiGHS; baseline_options.milp.time_limit_s "
              "sets it; leave milp out of policies to skip it)", flush=True)

    def set_seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    def reset(self) -> None:
        self.targets = None

    def act(self, td, position_m):
        b = position_m.shape[0]
        plan = fresh_episode(td)
        if self.targets is None or self.targets.shape[0] != b:
            self.targets = position_m.clone()
            plan = torch.ones_like(plan)
        plans = td.get(PLAN_KEY).cpu() if self.graph.stacked else None
        for i in torch.nonzero(plan)[:, 0].tolist():
            graph = self.cpu_graph if plans is None else self.cpu_graph.plan_graph(int(plans[i]))
            targets, self.last_plan = plan_scenario(position_m[i].cpu(), graph, self.config, self.generator,
                                                    self.warm_start, **self.options)
            self.plans.append(self.last_plan)
            self.targets[i] = targets.to(self.targets.device)
        return navigate_to_points(position_m, self.targets, self.scenario_graph(td), self.config)

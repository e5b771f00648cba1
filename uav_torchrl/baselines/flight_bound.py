"""A flight-aware upper bound on the coverage score: an LP on a time-expanded zone graph (docs/evaluation.md).

Every real trajectory of the env maps to a feasible point of the LP built here, so the LP optimum
bounds the coverage score of every policy (the SINR condition is dropped: a relaxation). Pieces:

- ``zone_distance_lower_bound_m``: for every pair of zones (a, b), a lower bound on the length of any
  wall-avoiding path from a point of zone a to a point of zone b (the free-space distance between
  the two squares, and the exact visibility-graph shortest path between their centres minus two
  half diagonals);
- ``generous_cover``: zone m is in the set of zone z (expanded by e metres) if some point within
  e of zone z, in a zone the UAV can reach within e, can cover m by the env's own coverage rule;
- ``max_zones_in_disk``: the most zone centres one closed disk of radius R_c can hold;
- ``build_flight_lp``: UAV flows between zones at coarse times tau_j (every ``coarse_slots`` slots),
  coverage variables per coarse time and zone;
- ``lagrangian_bound``: the LP's Lagrangian value for ANY multipliers of its coverage rows, the flow rows
  kept exact (a heaviest-path dynamic programme per take-off group): a certified bound whether or not
  the multipliers are optimal; ``lagrangian_solve`` chooses them (L-BFGS-B on a log-sum-exp smoothing);
- ``certified_lower_bound``: weak duality with the primal boxes for any LP and any dual vector;
- ``flight_upper_bound(config)``: the least Lagrangian bound found, cached per config.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import torch

from uav_torchrl.envs import UAVEnvConfig
from uav_torchrl.jsonio import dump_json
from uav_torchrl.world import coverage_table, load_floorplan, zone_centres_m

BOUND_VERSION = 2  # bump when the LP changes: cached values of older versions are ignored
DEFAULT_CACHE_DIR = os.environ.get("UAV_TORCHRL_CACHE", "outputs/cache/flight_bound")
SHIPPED_PATH = Path(__file__).with_name("flight_bounds.json")
"""The bounds of the built-in env presets (configs/env/*.yaml), keyed by cache key: written by
recipes/ship_flight_bounds.py, read first by solve_flight_bound."""


# --------------------------------------------------------------------------- geometry
def _proper_crossing(p0: torch.Tensor, p1: torch.Tensor, walls_m: torch.Tensor) -> torch.Tensor:
    """Whether segments p0-p1 [..., 2] properly cross (interiors, strictly) any wall [W, 4]: bool [...].

    Touching a wall end or running along a wall does not count, so paths this test lets through
    include ones the env forbids (generous: distances computed with it are lower bounds).
    """
    if walls_m.shape[0] == 0:
        return torch.zeros(p0.shape[:-1], dtype=torch.bool)
    q0, q1 = walls_m[:, :2], walls_m[:, 2:]
    a, b = p0[..., None, :], p1[..., None, :]

    def orient(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])

    o1, o2 = orient(a, b, q0), orient(a, b, q1)
    o3, o4 = orient(q0, q1, a), orient(q0, q1, b)
    return ((o1 * o2 < 0) & (o3 * o4 < 0)).any(-1)


def _vertex_sectors(ends: torch.Tensor, walls_m: torch.Tensor, area_m: float) -> list[torch.Tensor]:
    """Per wall end e [E, 2]: the sorted angles (rad) of the walls leaving e (the hall's sides included).

    The rays cut the directions around e into sectors; a path can bend at e only within one sector
    (it may go round a free wall end, never through a point where walls or the hall's side meet).
    """
    side = torch.tensor([[0, 0, area_m, 0], [area_m, 0, area_m, area_m], [area_m, area_m, 0, area_m],
                         [0, area_m, 0, 0]], dtype=torch.float64)
    segs = torch.cat([walls_m, side])
    out = []
    for e in ends:
        rays = []
        for x0, y0, x1, y1 in segs.tolist():
            a, b = torch.tensor([x0, y0], dtype=torch.float64), torch.tensor([x1, y1], dtype=torch.float64)
            ab = b - a
            t = float(((e - a) @ ab) / (ab @ ab))
            if not -1e-9 <= t <= 1 + 1e-9 or float(torch.linalg.vector_norm(a + t * ab - e)) > 1e-6:
                continue
            for other, ok in ((a, t > 1e-9), (b, t < 1 - 1e-9)):
                if ok:
                    d = other - e
                    rays.append(math.atan2(float(d[1]), float(d[0])))
        out.append(torch.tensor(sorted(rays), dtype=torch.float64))
    return out


def _sector_of(angle: torch.Tensor, rays: torch.Tensor) -> torch.Tensor:
    """Membership [..., S] of directions [...] in the closed sectors between consecutive rays (S = rays,
    or one sector without rays); a direction along a ray belongs to both neighbouring sectors."""
    if rays.numel() <= 1:
        return torch.ones(*angle.shape, 1, dtype=torch.bool)
    two_pi = 2 * math.pi
    lo = rays
    width = torch.cat([rays[1:] - rays[:-1], rays[:1] + two_pi - rays[-1:]])  # [S]
    rel = torch.remainder(angle[..., None] - lo + 1e-9, two_pi)
    return rel <= width + 2e-9


def _shortest_paths_between_points(
    points: torch.Tensor, walls_m: torch.Tensor, area_m: float, chunk: int = 256
) -> torch.Tensor:
    """Euclidean shortest wall-avoiding path lengths between all points [P, 2] (float64): [P, P].

    Visibility graph on the points and the wall end points (the infimum of path lengths in the
    closure of the free space bends only at wall ends); legs = no proper crossing of a wall; a bend
    at a wall end must stay within one of the sectors the walls meeting there leave free.
    """
    p = points.double()
    w = walls_m.double()
    inf = torch.tensor(float("inf"), dtype=torch.float64)
    n = p.shape[0]
    direct = torch.empty(n, n, dtype=torch.float64)
    for s in range(0, n, chunk):
        blk = p[s : s + chunk]
        dist = torch.cdist(blk, p)
        blocked = _proper_crossing(blk[:, None, :].expand(-1, n, -1), p[None].expand(blk.shape[0], -1, -1), w)
        direct[s : s + chunk] = torch.where(blocked, inf, dist)
    if w.shape[0] == 0:
        return direct
    ends = torch.cat([w[:, :2], w[:, 2:]]).unique(dim=0)
    rays = _vertex_sectors(ends, w, area_m)
    # graph nodes: (wall end, sector)
    node_end = torch.cat([torch.full((max(1, r.numel()),), i) for i, r in enumerate(rays)])
    v = node_end.shape[0]

    def member(towards: torch.Tensor) -> torch.Tensor:
        """[B, V]: is the direction from each node's wall end towards points [B, 2] in that node's sector."""
        d = towards[None, :, :] - ends[:, None, :]  # [E, B, 2]
        ang = torch.atan2(d[..., 1], d[..., 0])
        cols = [_sector_of(ang[i], rays[i]) for i in range(ends.shape[0])]  # [B, S_i]
        return torch.cat(cols, -1)  # [B, V]

    e = ends.shape[0]
    ee = torch.cdist(ends, ends)
    ee = torch.where(_proper_crossing(ends[:, None].expand(-1, e, -1), ends[None].expand(e, -1, -1), w), inf, ee)
    ee.fill_diagonal_(inf)
    into = member(ends)  # [E(target end as the 'towards' point), V]: direction from node's end to that end
    vv = ee[node_end][:, node_end]  # [V, V]
    ok = into[node_end].T & into[node_end]  # ok[a, b]: dir from end(a) to end(b) in sector a; and b's likewise
    vv = torch.where(ok, vv, inf)
    vv.fill_diagonal_(0.0)
    for k in range(v):
        vv = torch.minimum(vv, vv[:, k : k + 1] + vv[k : k + 1, :])
    pe = torch.cdist(p, ends)
    pe = torch.where(_proper_crossing(p[:, None].expand(-1, e, -1), ends[None].expand(n, -1, -1), w), inf, pe)
    pv = torch.where(member(p), pe[:, node_end], inf)  # [P, V]
    via = (pv[:, :, None] + vv[None]).amin(1)  # [P, V]: point -> ... -> node
    out = direct.clone()
    for s in range(0, n, chunk):
        out[s : s + chunk] = torch.minimum(out[s : s + chunk], (via[s : s + chunk, None, :] + pv[None]).amin(-1))
    return out


def _walls_through_interior(walls_m: torch.Tensor, area_m: float, grid_size: int) -> torch.Tensor:
    """[M] bool: zones whose open interior some wall meets (their centre does not see all of them)."""
    from uav_torchrl.world.coverage import _segments_meet_square

    zone_m = area_m / grid_size
    centres = zone_centres_m(area_m, grid_size).double()
    if walls_m.shape[0] == 0:
        return torch.zeros(grid_size**2, dtype=torch.bool)
    shrink = 1e-6 * zone_m
    lo, hi = centres - 0.5 * zone_m + shrink, centres + 0.5 * zone_m - shrink
    w = walls_m.double()
    return _segments_meet_square(w[:, None, :2], w[:, None, 2:], lo[None], hi[None]).any(0)


def _square_gap_m(grid_size: int, zone_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-axis gaps [M, M] (metres, float64) between the closed squares of every pair of zones."""
    idx = torch.arange(grid_size**2)
    row, col = idx // grid_size, idx % grid_size
    gx = ((col[:, None] - col[None]).abs() - 1).clamp_min(0).double() * zone_m
    gy = ((row[:, None] - row[None]).abs() - 1).clamp_min(0).double() * zone_m
    return gx, gy


@lru_cache(maxsize=8)
def _distance_lower_bound(floorplan: str, area_m: float, grid_size: int, manhattan: bool) -> torch.Tensor:
    walls_m = load_floorplan(floorplan, area_m).walls_m
    zone_m = area_m / grid_size
    gx, gy = _square_gap_m(grid_size, zone_m)
    free = gx + gy if manhattan else torch.sqrt(gx * gx + gy * gy)
    if walls_m.shape[0] == 0:
        return free
    sp = _shortest_paths_between_points(zone_centres_m(area_m, grid_size), walls_m, area_m)
    clean = ~_walls_through_interior(walls_m, area_m, grid_size)
    # from any point of a clean zone its centre is in sight, at most half a diagonal away
    via_centres = sp - 2.0 * (zone_m / math.sqrt(2.0)) * (1.0 + 1e-9)
    via_centres = torch.where(clean[:, None] & clean[None], via_centres, torch.zeros_like(via_centres))
    return torch.maximum(free, via_centres)


def zone_distance_lower_bound_m(config: UAVEnvConfig) -> torch.Tensor:
    """[M, M] float64: a lower bound on the flown length of any legal path from zone a to zone b.

    A move is a segment of length step_length_m (continuous mode: at most that) that touches no
    wall, so a path of n moves has Euclidean length <= n * step_length_m; with the 5 axis moves its
    Manhattan length is the same. Bound = max(free-space distance between the closed squares
    (Manhattan for 5 actions, Euclidean otherwise), SP(c_a, c_b) - 2 * half diagonal), where SP is
    the exact Euclidean shortest wall-avoiding path between the zone centres (triangle inequality:
    a UAV position p in a zone whose interior no wall meets sees the centre at <= zone_m / sqrt 2).
    """
    c = config
    manhattan = c.action_mode == "discrete" and c.num_actions == 5
    return _distance_lower_bound(c.floorplan, float(c.area_m), c.grid_size, manhattan)


def max_zones_in_disk(radius_zones: float) -> int:
    """The largest number of points of the unit lattice Z^2 in one closed disk of radius r (any centre).

    The deepest point of an arrangement of equal closed disks around the lattice points lies on two
    circles (or the disks do not meet): candidates are the intersections of the circle around the
    origin with the circles around every lattice point within 2 r (by translation symmetry).
    """
    r = float(radius_zones)
    if r < 0.5:
        return 1
    k = int(math.ceil(2 * r)) + 1
    d = torch.arange(-k, k + 1, dtype=torch.float64)
    yy, xx = torch.meshgrid(d, d, indexing="ij")
    lattice = torch.stack([xx.reshape(-1), yy.reshape(-1)], -1)  # [N, 2]
    q = lattice[(lattice.norm(dim=-1) > 0) & (lattice.norm(dim=-1) <= 2 * r)]
    half = q / 2
    h = torch.sqrt((r * r - (q * q).sum(-1) / 4).clamp_min(0))[:, None]
    perp = torch.stack([-q[:, 1], q[:, 0]], -1) / q.norm(dim=-1, keepdim=True)
    cand = torch.cat([half + h * perp, half - h * perp, torch.zeros(1, 2, dtype=torch.float64)])
    dist = torch.cdist(cand, lattice)
    return int((dist <= r * (1 + 1e-9) + 1e-9).sum(-1).max())


def generous_cover(config: UAVEnvConfig, expansion_m: float, distance_lb_m: torch.Tensor | None = None) -> torch.Tensor:
    """[M, M] bool: cover[z, m] if a UAV within ``expansion_m`` of flight from zone z can cover zone m.

    From a zone z', zone m is coverable if some point of z' is within R_c of the centre of m and the
    env's visibility table says the centre of m is visible from z' or may be (ambiguous pairs). The
    zones z' a UAV can be in: z itself (expansion 0), or every z' with distance lower bound <= e. The
    distance from the square z to the centre of m must also be <= R_c + e.
    """
    c = config
    g, zone_m = c.grid_size, c.zone_m
    walls_m = load_floorplan(c.floorplan, c.area_m).walls_m
    table = coverage_table(walls_m, c.area_m, g, c.coverage_range_m)
    m = g * g
    idx = torch.arange(m)
    row, col = idx // g, idx % g
    trow = row[:, None] + table.offsets[:, 1]
    tcol = col[:, None] + table.offsets[:, 0]
    inside = (trow >= 0) & (trow < g) & (tcol >= 0) & (tcol < g)
    ok = inside & (table.visible | table.ambiguous)
    base = torch.zeros(m, m + 1, dtype=torch.bool)
    target = torch.where(ok, trow * g + tcol, torch.full_like(trow, m))
    base.scatter_(1, target, torch.ones_like(ok))
    base = base[:, :m]
    if expansion_m <= 0:
        return base
    lb = zone_distance_lower_bound_m(c) if distance_lb_m is None else distance_lb_m
    near = lb <= expansion_m + 1e-9  # [z, z']
    cover = (near.double() @ base.double()) > 0
    # the centre of m within R_c + e of the square z
    centres = zone_centres_m(c.area_m, g).double()
    # gap from square z (axis-aligned, half width zone_m / 2) to the point c_m
    gap = ((centres[None, :, :] - centres[:, None, :]).abs() - zone_m / 2).clamp_min(0)  # [z, m, 2]
    within = (gap * gap).sum(-1) <= (c.coverage_range_m + expansion_m) ** 2 * (1 + 1e-9)
    return cover & within


# --------------------------------------------------------------------------- the LP
@dataclass
class FlightLP:
    """The LP in SciPy's form: minimise c @ x subject to A_ub x <= b_ub, A_eq x = b_eq, bounds."""

    c: np.ndarray
    a_ub: Any
    b_ub: np.ndarray
    a_eq: Any
    b_eq: np.ndarray
    bounds: np.ndarray  # [n, 2]
    scale: float  # score = -(c @ x) * scale
    sizes: dict[str, int]
    times: list[int]
    y_time: np.ndarray | None = None  # [coverage vars]: the coarse time index j of each Y[j, m]
    flow: dict[str, Any] | None = None  # the flow network: node_group, node_time [nodes], arc_from, arc_to
    # [arcs] (node variable indices), group_k [groups], start_nodes (per group), disk_rows (the one-disk
    # row of each coarse time, indices into a_ub); nodes are variables 0..nodes-1


def start_groups(config: UAVEnvConfig) -> list[tuple[list[int], int]]:
    """(zones a UAV of the group may start in, number of UAVs) per take-off group, as in the env.

    above_bs: UAVs 0..K/2-1 start above BS 0 at (0, 0), the rest above BS 1 at (area, area) (all
    above BS 0 with one BS), jittered by up to start_jitter_m into the hall: the start zones are those
    meeting the jitter square at the corner. random: one group that may start anywhere.
    """
    c = config
    g, zone_m = c.grid_size, c.zone_m
    if c.start == "random":
        return [(list(range(g * g)), c.num_uavs)]
    reach = int(min(g - 1, math.floor(c.start_jitter_m / zone_m)))
    low = [r * g + q for r in range(reach + 1) for q in range(reach + 1)]
    high_start = int(max(0, math.floor((c.area_m - c.start_jitter_m) / zone_m)))
    high = [r * g + q for r in range(high_start, g) for q in range(high_start, g)]
    if c.num_bs == 1:
        return [(low, c.num_uavs)]
    groups = [(low, c.num_uavs // 2), (high, c.num_uavs - c.num_uavs // 2)]
    return [grp for grp in groups if grp[1] > 0]


def _slot_assignment(episode_steps: int, coarse_slots: int) -> tuple[list[int], list[int], list[int]]:
    """Coarse times tau_j (0, D, 2D, ..., T), the slots each one stands for (slot t = 1..T goes to the
    nearest tau_j, ties to the earlier), and the largest |t - tau_j| of each."""
    t_end = episode_steps
    times = list(range(0, t_end, coarse_slots)) + [t_end]
    count = [0] * len(times)
    reach = [0] * len(times)
    j = 0
    for t in range(1, t_end + 1):
        while j + 1 < len(times) and abs(times[j + 1] - t) < abs(t - times[j]):
            j += 1
        count[j] += 1
        reach[j] = max(reach[j], abs(t - times[j]))
    return times, count, reach


def block_nodes(values: np.ndarray, grid_size: int, block: int, reduce, axes: int) -> np.ndarray:
    """``values`` over zones on its first ``axes`` axes (M each) reduced (np.min / np.max / np.any)
    over the block x block squares of zones: [(G / block)^2] per axis, row-major like the zones."""
    gb = grid_size // block
    split = values.reshape(*[d for _ in range(axes) for d in (gb, block, gb, block)], *values.shape[axes:])
    out = reduce(split, axis=tuple(4 * i + k for i in range(axes) for k in (1, 3)))
    return out.reshape(*[gb * gb] * axes, *values.shape[axes:])


def build_flight_lp(config: UAVEnvConfig, coarse_slots: int = 5, block: int = 1) -> FlightLP:
    """The time-expanded LP of ``flight_upper_bound`` (see its docstring and docs/evaluation.md).

    ``block`` > 1: the UAV masses live on squares of block x block zones (the coverage variables
    stay per zone): a square's distance lower bound is the least of its zones', its cover set the
    union of theirs and its one-disk cap the largest: every real trajectory is still feasible
    (a looser relaxation, a far smaller LP)."""
    import scipy.sparse as sp

    c = config
    if not isinstance(coarse_slots, int) or isinstance(coarse_slots, bool) or coarse_slots < 1:
        raise ValueError(f"coarse_slots={coarse_slots!r}: must be an integer >= 1")
    if not isinstance(block, int) or isinstance(block, bool) or block < 1 or c.grid_size % block:
        raise ValueError(f"block={block!r}: must be an integer >= 1 dividing grid_size={c.grid_size}")
    m = c.num_zones
    mb = m // (block * block)  # node zones: squares of block x block zones
    step_m = c.step_length_m
    lb = zone_distance_lower_bound_m(c).numpy()
    node_lb = block_nodes(lb, c.grid_size, block, np.min, 2)
    times, count, reach = _slot_assignment(c.episode_steps, coarse_slots)
    zones = np.arange(m)
    node_of = (zones // c.grid_size // block) * (c.grid_size // block) + (zones % c.grid_size) // block
    groups = [(sorted({int(node_of[z]) for z in start}), k) for start, k in start_groups(c)]
    n_times = len(times)
    cmax = max_zones_in_disk(c.coverage_range_m / c.zone_m)
    tol = 1e-9

    # node variables n[g, j, z] for zones group g can be in at tau_j
    node_index: list[list[np.ndarray]] = []  # [g][j] -> zone -> var index or -1
    next_var = 0
    node_zone_of_var: list[tuple[int, int, int]] = []
    for gi, (start, _) in enumerate(groups):
        earliest = node_lb[start].min(0) if len(start) < mb else np.zeros(mb)
        per_time = []
        for j, tau in enumerate(times):
            alive = earliest <= tau * step_m + tol
            if j == 0:
                alive = np.zeros(mb, dtype=bool)
                alive[start] = True
            ids = np.full(mb, -1, dtype=np.int64)
            zs = np.nonzero(alive)[0]
            ids[zs] = np.arange(next_var, next_var + len(zs))
            next_var += len(zs)
            node_zone_of_var.extend((gi, j, int(z)) for z in zs)
            per_time.append(ids)
        node_index.append(per_time)
    n_nodes = next_var

    # arc variables between consecutive coarse times
    eq_rows, eq_cols, eq_vals = [], [], []
    n_eq = 0
    arc_from, arc_to = [], []
    for gi in range(len(groups)):
        for j in range(n_times - 1):
            dt = times[j + 1] - times[j]
            src, dst = node_index[gi][j], node_index[gi][j + 1]
            zs, zd = np.nonzero(src >= 0)[0], np.nonzero(dst >= 0)[0]
            ok = node_lb[np.ix_(zs, zd)] <= dt * step_m + tol
            a, b = np.nonzero(ok)
            arc_from.append(src[zs[a]])
            arc_to.append(dst[zd[b]])
    arc_from = np.concatenate(arc_from) if arc_from else np.zeros(0, dtype=np.int64)
    arc_to = np.concatenate(arc_to) if arc_to else np.zeros(0, dtype=np.int64)
    n_arcs = len(arc_from)
    arc_ids = np.arange(n_nodes, n_nodes + n_arcs)
    # conservation: node = sum of out-arcs (all but the last time), node = sum of in-arcs (all but j = 0)
    has_out = np.zeros(n_nodes, dtype=bool)
    has_out[arc_from] = True
    first_of = np.zeros(n_nodes, dtype=bool)
    last_of = np.zeros(n_nodes, dtype=bool)
    for gi in range(len(groups)):
        first_of[node_index[gi][0][node_index[gi][0] >= 0]] = True
        last_of[node_index[gi][-1][node_index[gi][-1] >= 0]] = True
    out_nodes = np.nonzero(~last_of)[0]
    in_nodes = np.nonzero(~first_of)[0]
    row_out = np.full(n_nodes, -1)
    row_out[out_nodes] = np.arange(len(out_nodes))
    row_in = np.full(n_nodes, -1)
    row_in[in_nodes] = np.arange(len(out_nodes), len(out_nodes) + len(in_nodes))
    n_eq = len(out_nodes) + len(in_nodes)
    eq_rows = [row_out[out_nodes], row_in[in_nodes], row_out[arc_from], row_in[arc_to]]
    eq_cols = [out_nodes, in_nodes, arc_ids, arc_ids]
    eq_vals = [np.ones(len(out_nodes)), np.ones(len(in_nodes)), -np.ones(n_arcs), -np.ones(n_arcs)]
    # start supply per group
    b_eq = [np.zeros(n_eq)]
    for gi, (start, k) in enumerate(groups):
        ids = node_index[gi][0][start]
        eq_rows.append(np.full(len(ids), n_eq))
        eq_cols.append(ids)
        eq_vals.append(np.ones(len(ids)))
        b_eq.append(np.array([float(k)]))
        n_eq += 1

    # coverage variables Y[j, m] (slots of zone m covered among those tau_j stands for)
    ub_rows, ub_cols, ub_vals = [], [], []
    n_ub = 0
    y_start = n_nodes + n_arcs
    next_var = y_start
    y_bounds, y_time, disk_rows = [], [], []
    cover_cache: dict[int, torch.Tensor] = {}
    zone_lb = torch.from_numpy(lb)
    for j, tau in enumerate(times):
        if count[j] == 0:
            continue
        e = reach[j] * step_m
        key = reach[j]
        if key not in cover_cache:
            cover_cache[key] = generous_cover(c, e, zone_lb)
        cov = cover_cache[key].numpy()  # [z, m]
        cap = np.minimum(cov.sum(1), cmax).astype(np.float64)  # zones one UAV covers per slot at most
        cov, cap = block_nodes(cov, c.grid_size, block, np.any, 1), block_nodes(cap, c.grid_size, block, np.max, 1)
        nodes_z, nodes_v = [], []
        for gi in range(len(groups)):
            ids = node_index[gi][j]
            zs = np.nonzero(ids >= 0)[0]
            nodes_z.append(zs)
            nodes_v.append(ids[zs])
        nodes_z = np.concatenate(nodes_z)
        nodes_v = np.concatenate(nodes_v)
        sub = cov[nodes_z]  # [nodes, M]
        reachable = sub.any(0)
        ms = np.nonzero(reachable)[0]
        y_ids = np.arange(next_var, next_var + len(ms))
        next_var += len(ms)
        y_bounds.append(np.full(len(ms), float(count[j])))
        y_time.append(np.full(len(ms), j))
        # Y[j, m] - count_j * sum of node masses that can cover m <= 0
        row_of_m = np.full(m, -1)
        row_of_m[ms] = np.arange(n_ub, n_ub + len(ms))
        ni, mi = np.nonzero(sub)
        ub_rows += [row_of_m[ms], row_of_m[mi]]
        ub_cols += [y_ids, nodes_v[ni]]
        ub_vals += [np.ones(len(ms)), np.full(len(ni), -float(count[j]))]
        n_ub += len(ms)
        # sum_m Y[j, m] - count_j * sum_z cap(z) n[j, z] <= 0 (a UAV covers at most cap zones per slot)
        ub_rows += [np.full(len(ms), n_ub), np.full(len(nodes_v), n_ub)]
        ub_cols += [y_ids, nodes_v]
        ub_vals += [np.ones(len(ms)), -float(count[j]) * cap[nodes_z]]
        disk_rows.append(n_ub)
        n_ub += 1
    n_vars = next_var
    a_eq = sp.csr_matrix((np.concatenate(eq_vals), (np.concatenate(eq_rows), np.concatenate(eq_cols))),
                         shape=(n_eq, n_vars))
    a_ub = sp.csr_matrix((np.concatenate(ub_vals), (np.concatenate(ub_rows), np.concatenate(ub_cols))),
                         shape=(n_ub, n_vars))
    cost = np.zeros(n_vars)
    cost[y_start:] = -1.0
    # finite boxes implied by the rows (a group's mass and flows are at most its K_g, Y[j, m] at most
    # n_j): they leave the LP's feasible set as it is and make the dual objective of any dual vector
    # finite (certified_lower_bound)
    group_k = np.array([float(k) for _, k in groups])
    node_group = np.array([gi for gi, _, _ in node_zone_of_var], dtype=np.int64)
    bounds = np.zeros((n_vars, 2))
    bounds[:n_nodes, 1] = group_k[node_group]
    bounds[n_nodes:y_start, 1] = group_k[node_group[arc_from]] if n_arcs else []
    bounds[y_start:, 1] = np.concatenate(y_bounds) if y_bounds else []
    return FlightLP(
        c=cost, a_ub=a_ub, b_ub=np.zeros(n_ub), a_eq=a_eq, b_eq=np.concatenate(b_eq), bounds=bounds,
        scale=1.0 / (c.episode_steps * m),
        sizes={"variables": n_vars, "nodes": n_nodes, "arcs": n_arcs, "coverage_vars": n_vars - y_start,
               "rows_eq": n_eq, "rows_ub": n_ub, "nonzeros": int(a_eq.nnz + a_ub.nnz)},
        times=times, y_time=np.concatenate(y_time) if y_time else np.zeros(0, dtype=np.int64),
        flow={"node_group": node_group, "node_time": np.array([j for _, j, _ in node_zone_of_var], dtype=np.int64),
              "arc_from": arc_from, "arc_to": arc_to, "group_k": group_k, "disk_rows": np.array(disk_rows, dtype=np.int64),
              "start_nodes": [node_index[gi][0][start] for gi, (start, _) in enumerate(groups)]},
    )


# --------------------------------------------------------------------------- certified value
def stacked_rows(lp: FlightLP) -> tuple[Any, np.ndarray, np.ndarray]:
    """The LP's rows as one matrix A [R, n] with row_lo <= A x <= row_hi (inequalities first)."""
    import scipy.sparse as sp

    a = sp.vstack([lp.a_ub, lp.a_eq]).tocsr()
    lo = np.concatenate([np.full(lp.a_ub.shape[0], -np.inf), lp.b_eq])
    hi = np.concatenate([lp.b_ub, lp.b_eq])
    return a, lo, hi


def certified_lower_bound(
    c: np.ndarray, a: Any, row_lo: np.ndarray, row_hi: np.ndarray, col_lo: np.ndarray, col_hi: np.ndarray,
    row_dual: np.ndarray,
) -> float:
    """A lower bound on min c @ x s.t. row_lo <= A x <= row_hi, col_lo <= x <= col_hi, from ANY row duals y [R].

    Weak (Lagrangian) duality: for every feasible x, c x = (c - A^T y) x + y (A x) >= sum_j min over
    x_j in [l_j, u_j] of d_j x_j + sum_i min over r_i in [lo_i, hi_i] of y_i r_i, with d = c - A^T y.
    Entries of y that would make a row's term -inf (y_i > 0 on a row without a finite lower end, y_i < 0
    without an upper end) are set to 0 first; the boxes must be finite where d_j could have either sign.
    Float rounding is covered by a margin of 1e-12 of the terms' magnitudes. Shapes: c, col_lo, col_hi [n].
    """
    y = np.asarray(row_dual, dtype=np.float64).copy()
    y[~np.isfinite(y)] = 0.0
    y[(y > 0) & ~np.isfinite(row_lo)] = 0.0
    y[(y < 0) & ~np.isfinite(row_hi)] = 0.0
    d = np.asarray(c, dtype=np.float64) - a.T @ y
    with np.errstate(invalid="ignore"):
        row_terms = np.where(y > 0, y * row_lo, np.where(y < 0, y * row_hi, 0.0))
        col_terms = np.where(d > 0, d * col_lo, np.where(d < 0, d * col_hi, 0.0))
    if not (np.isfinite(row_terms).all() and np.isfinite(col_terms).all()):
        return -math.inf
    scale = abs(a).T @ np.abs(y) + np.abs(c)  # bounds the rounding error of d, per column
    box = np.maximum(np.abs(col_lo), np.abs(col_hi))
    margin = 1e-12 * (np.abs(row_terms).sum() + np.abs(col_terms).sum() + float(scale @ box)) + 1e-12
    return float(math.fsum(row_terms) + math.fsum(col_terms) - margin)


def _arcs_by_time(lp: FlightLP) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per coarse step j: (src, dst [arcs from time j, sorted by src], segment starts, the distinct
    src), for the dynamic programmes over the flow network."""
    f = lp.flow
    order = np.argsort(f["arc_from"], kind="stable")
    a_from, a_to = f["arc_from"][order], f["arc_to"][order]
    arc_time = f["node_time"][a_from]
    per_time = []
    for j in range(int(f["node_time"].max()) if len(a_from) else 0):
        sel = np.nonzero(arc_time == j)[0]
        src, dst = a_from[sel], a_to[sel]
        starts = np.r_[0, np.nonzero(np.diff(src))[0] + 1] if len(src) else np.zeros(0, dtype=np.int64)
        per_time.append((src, dst, starts, src[starts]))
    return per_time


def lagrangian_bound(lp: FlightLP, v: np.ndarray, arcs: list | None = None) -> float:
    """The flight LP's Lagrangian bound (a score) for multipliers v [rows_ub] of its inequality rows,
    with the flow rows kept exact. Valid for ANY v (negative entries count as 0).

    For every feasible x: sum Y <= sum Y + v (b_ub - A_ub x) (v >= 0) = v b_ub + the sum over the
    variables of their weight d = (1 on Y) - A_ub^T v times x. Its maximum over the Y box is the sum of
    the positive weights times the Y upper ends; over the flow polytope (K_g units from the start
    zones through the time-expanded graph, a network matrix: its vertices are integral paths) it is
    K_g times the heaviest path of each group, by a dynamic programme backwards over the coarse times.
    So the value is at least the LP optimum (equal at an optimal dual), hence above every policy.
    A margin of 1e-12 of the magnitudes covers float rounding.
    """
    f = lp.flow
    arcs = _arcs_by_time(lp) if arcs is None else arcs
    v = np.maximum(np.asarray(v, dtype=np.float64), 0.0)
    n_nodes = len(f["node_group"])
    y0 = len(lp.c) - len(lp.y_time)
    weight = -(lp.a_ub.T @ v)
    if np.any(weight[n_nodes:y0] != 0.0):  # the dynamic programme gives the arcs no weight of their own
        raise ValueError("lagrangian_bound: the inequality rows must not involve the arc variables")
    gain = 1.0 + weight[y0:]
    total = math.fsum(np.maximum(gain, 0.0) * lp.bounds[y0:, 1]) + math.fsum(v * lp.b_ub)
    best = weight[:n_nodes].copy()  # heaviest path weight from each node to the last coarse time
    for src, dst, starts, nodes in reversed(arcs):
        if len(src):
            best[nodes] = weight[nodes] + np.maximum.reduceat(best[dst], starts)
    for gi, start in enumerate(f["start_nodes"]):
        total += float(f["group_k"][gi]) * float(best[start].max())
    margin = 1e-12 * (float(np.abs(weight).sum()) * max(1.0, float(f["group_k"].sum())) + abs(total)) + 1e-12
    return min(1.0, (total + margin) * lp.scale)


def _smoothed_lagrangian(lp: FlightLP, v: np.ndarray, mu: float, arcs: list, primal: bool = False):
    """lagrangian_bound (times T M) with every max replaced by a log-sum-exp of temperature mu (above it,
    by at most mu times the log of the choices): (value, gradient [rows_ub]), and with ``primal`` the
    soft maximiser x [vars] too (near an LP optimum at a low mu). Only to choose v."""
    from scipy.special import expit, logsumexp

    f = lp.flow
    n_nodes = len(f["node_group"])
    y0 = len(lp.c) - len(lp.y_time)
    weight = -(lp.a_ub.T @ v)
    gain = (1.0 + weight[y0:]) / mu
    y_up = lp.bounds[y0:, 1]
    value = float((mu * y_up * np.logaddexp(0.0, gain)).sum()) + float(v @ lp.b_ub)
    x = np.zeros(len(lp.c))
    x[y0:] = y_up * expit(gain)
    w = weight[:n_nodes] / mu
    beta = w.copy()  # log of the summed exp(path weight / mu) from each node on
    for src, dst, starts, nodes in reversed(arcs):
        if len(src):
            val = beta[dst]
            top = np.maximum.reduceat(val, starts)
            spread = np.exp(val - np.repeat(top, np.diff(np.r_[starts, len(src)])))
            beta[nodes] = w[nodes] + top + np.log(np.add.reduceat(spread, starts))
    prob = np.zeros(n_nodes)  # expected UAVs per node under the Gibbs distribution of the paths
    for gi, start in enumerate(f["start_nodes"]):
        k, log_z = float(f["group_k"][gi]), logsumexp(beta[start])
        value += k * mu * log_z
        prob[start] += k * np.exp(beta[start] - log_z)
    for src, dst, starts, nodes in arcs:
        if len(src):
            prob += np.bincount(dst, weights=prob[src] * np.exp(beta[dst] - beta[src] + w[src]), minlength=n_nodes)
    x[:n_nodes] = prob
    grad = lp.b_ub - lp.a_ub @ x
    return (value, grad, x) if primal else (value, grad)


TEMPERATURES = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003)


def lagrangian_solve(lp: FlightLP, v: np.ndarray | None = None, temperatures=TEMPERATURES, iterations: int = 300,
                     time_limit_s: float = 600.0, verbose: bool = False) -> tuple[float, np.ndarray]:
    """Multipliers by L-BFGS-B (v >= 0) on the smoothed Lagrangian, one temperature after another (each
    from the last one's v), scoring each with the exact lagrangian_bound: (least bound, its v [rows_ub]).
    Start (v None): 1 on the one-disk rows (the bound K c_max / M), 0 elsewhere."""
    from scipy.optimize import minimize

    arcs = _arcs_by_time(lp)
    if v is None:
        v = np.zeros(lp.a_ub.shape[0])
        v[lp.flow["disk_rows"]] = 1.0
    v = np.maximum(np.asarray(v, dtype=np.float64), 0.0)
    best, best_v, start = lagrangian_bound(lp, v, arcs), v.copy(), time.perf_counter()
    deadline = start + time_limit_s

    def fun(z, mu):
        if time.perf_counter() > deadline:
            raise TimeoutError
        val, grad = _smoothed_lagrangian(lp, z, mu, arcs)
        return val * lp.scale, grad * lp.scale

    for mu in temperatures:
        if time.perf_counter() > deadline:
            break
        trace = []
        try:
            res = minimize(fun, v, args=(mu,), jac=True, method="L-BFGS-B", bounds=[(0, None)] * len(v),
                           callback=lambda z: trace.append(z.copy()), options={"maxiter": iterations})
            v = np.maximum(res.x, 0.0)
        except TimeoutError:  # the last accepted iterate of this temperature
            v = trace[-1] if trace else v
        value = lagrangian_bound(lp, v, arcs)
        if value < best:
            best, best_v = value, v.copy()
        if verbose:
            print(f"flight-aware bound: temperature {mu:g}: {value:.5f} (least {best:.5f}, "
                  f"{time.perf_counter() - start:.0f} s)", flush=True)
    return best, best_v


def lp_coverage_profile(lp: FlightLP, v: np.ndarray, num_zones: int, mu: float = 0.003) -> tuple[np.ndarray, float]:
    """Where the LP's score comes from: the covered fraction per slot at each coarse time [times] of the
    soft maximiser of the smoothed Lagrangian at multipliers v and temperature mu (near an LP optimum
    when v is near optimal), and that point's score. A diagnostic, not a bound."""
    _, _, x = _smoothed_lagrangian(lp, np.maximum(v, 0.0), mu, _arcs_by_time(lp), primal=True)
    y0 = len(lp.c) - len(lp.y_time)
    per = np.bincount(lp.y_time, weights=x[y0:], minlength=len(lp.times))
    slots = np.zeros(len(lp.times))
    slots[lp.y_time] = lp.bounds[y0:, 1]
    return np.where(slots > 0, per / np.maximum(slots, 1.0) / num_zones, 0.0), float(x[y0:].sum() * lp.scale)


def static_cover_bound(config: UAVEnvConfig, cells_per_zone: int = 4, time_limit_s: float = 300.0,
                       verbose: bool = False) -> dict[str, float]:
    """An upper bound on the zones K UAVs can cover in ONE slot, anywhere in the hall (links dropped):
    the maximum-coverage MILP over cells of zone_m / cells_per_zone, a UAV count x_Q per cell Q, zone m
    coverable from Q when some point of Q is within R_c of its centre and the zone-level visibility
    table says visible or may be (generous_cover at 0), at most min(c_max, |set|) zones per UAV.
    Every real placement is a feasible point (each UAV in a cell of its own zone), so HiGHS's proven
    dual bound is a bound on every slot's covered fraction. -> {"bound", "best", "time_s"} (fractions)."""
    import scipy.sparse as sp
    from scipy.optimize import Bounds, LinearConstraint, milp

    c = config
    g, m, sub = c.grid_size, c.num_zones, int(cells_per_zone)
    base = generous_cover(c, 0.0).numpy()
    centres = zone_centres_m(c.area_m, g).double().numpy()
    n = g * sub
    row, col = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    lo = np.stack([col.ravel(), row.ravel()], -1) * (c.zone_m / sub)
    gap = np.maximum(0.0, np.maximum(lo[:, None, :] - centres[None], centres[None] - lo[:, None, :] - c.zone_m / sub))
    zone = (row.ravel() // sub) * g + col.ravel() // sub
    cover = ((gap * gap).sum(-1) <= c.coverage_range_m ** 2 * (1 + 1e-9)) & base[zone]  # [cells, M]
    cap = np.minimum(cover.sum(1), max_zones_in_disk(c.coverage_range_m / c.zone_m)).astype(float)
    q = len(zone)
    ci, mi = np.nonzero(cover)
    a = sp.vstack([
        sp.csr_matrix((np.r_[-np.ones(len(ci)), np.ones(m)], (np.r_[mi, np.arange(m)], np.r_[ci, q + np.arange(m)])),
                      shape=(m, q + m)),  # y_m <= UAVs that can cover m
        sp.csr_matrix((np.r_[-cap, np.ones(m)], (np.zeros(q + m, dtype=int), np.arange(q + m))), shape=(1, q + m)),
        sp.csr_matrix((np.ones(q), (np.zeros(q, dtype=int), np.arange(q))), shape=(1, q + m)),  # K UAVs
    ]).tocsr()
    lo_r = np.r_[np.full(m + 1, -np.inf), c.num_uavs]
    hi_r = np.r_[np.zeros(m + 1), c.num_uavs]
    start = time.perf_counter()
    res = milp(np.r_[np.zeros(q), -np.ones(m)] / m, constraints=LinearConstraint(a, lo_r, hi_r),
               integrality=np.r_[np.ones(q), np.zeros(m)],
               bounds=Bounds(np.zeros(q + m), np.r_[np.full(q, float(c.num_uavs)), np.ones(m)]),
               options={"time_limit": float(time_limit_s), "disp": bool(verbose)})
    dual = getattr(res, "mip_dual_bound", None)
    if dual is None or not np.isfinite(dual):
        raise RuntimeError(f"static_cover_bound: no dual bound from HiGHS ({res.message})")
    return {"bound": min(1.0, -float(dual) * (1 + 1e-6) + 1e-9), "best": -float(res.fun) if res.x is not None else 0.0,
            "time_s": time.perf_counter() - start}


def solve_lp_exact(lp: FlightLP, time_limit_s: float = 600.0, verbose: bool = False) -> float:
    """SciPy's HiGHS on the whole LP (small LPs; tests): its optimal row duals certified by
    certified_lower_bound, as a score. Raises RuntimeError when HiGHS does not reach optimality."""
    from scipy.optimize import linprog

    res = linprog(lp.c, A_ub=lp.a_ub, b_ub=lp.b_ub, A_eq=lp.a_eq, b_eq=lp.b_eq, bounds=lp.bounds, method="highs",
                  options={"time_limit": float(time_limit_s), "disp": bool(verbose)})
    if res.status != 0:
        raise RuntimeError(f"flight bound LP not solved: status {res.status} ({res.message})")
    a, lo, hi = stacked_rows(lp)
    y = np.concatenate([res.ineqlin.marginals, res.eqlin.marginals])
    return min(1.0, -certified_lower_bound(lp.c, a, lo, hi, lp.bounds[:, 0], lp.bounds[:, 1], y) * lp.scale)


# --------------------------------------------------------------------------- solve + cache
BOUND_FIELDS = ("num_uavs", "num_bs", "area_m", "grid_size", "floorplan", "decision_interval_s", "speed_kmh",
                "num_actions", "episode_steps", "coverage_range_m", "start_jitter_m", "action_mode", "start")
"""The config fields the bound depends on (it ignores the radio: the SINR condition is dropped)."""


def default_block(config: UAVEnvConfig, coarse_slots: int) -> int:
    """build_flight_lp's block by default: 2 where a coarse step flies more than two zones and
    grid_size is even, else 1. A node's arcs grow with the square of that flight: the small preset
    flies 3.2 zones (50 m) per step, 46 arcs per node, an LP of 3.7 M nonzeros that HiGHS does not
    finish (docs/evaluation.md); the paper preset 0.9 zones (1.2 M nonzeros, minutes)."""
    far = coarse_slots * config.step_length_m > 2 * config.zone_m
    return 2 if far and config.grid_size % 2 == 0 else 1


def bound_cache_key(config: UAVEnvConfig, coarse_slots: int, block: int | None = None, method: str = "lagrangian") -> str:
    """The hash of the fields in BOUND_FIELDS and the LP's options (block None: default_block)."""
    fields = {f: getattr(config, f) for f in BOUND_FIELDS}
    if config.floorplan.endswith((".yaml", ".yml")):  # a floor-plan file: its content matters, not its name
        fields["floorplan"] = Path(config.floorplan).read_text()
    block = default_block(config, coarse_slots) if block is None else block
    options = {"coarse_slots": coarse_slots, **({"block": block} if block != 1 else {}),
               **({"method": method} if method != "lagrangian" else {})}
    blob = json.dumps({"fields": fields, **options, "version": BOUND_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


_MEMORY: dict[str, dict[str, Any]] = {}


@lru_cache(maxsize=1)
def shipped_bounds() -> dict[str, dict[str, Any]]:
    """{cache key: solve_flight_bound's result} of the built-in presets, as shipped in the package."""
    return json.loads(SHIPPED_PATH.read_text()) if SHIPPED_PATH.is_file() else {}


def solve_estimate_s(nonzeros: int) -> float:
    """A rough time of the Lagrangian solve on one core: 1 s per 10,000 nonzeros (paper preset: 0.6 M
    nonzeros at R_c = 1 zone width, 57 s; 1.2 M at 3, 115 s)."""
    return nonzeros / 1e4


def solve_announcement(sizes: dict[str, int], time_limit_s: float) -> str:
    """The one line printed before a solve: what, its size, a time estimate, how to skip it."""
    estimate_s = solve_estimate_s(sizes["nonzeros"])
    return (f"flight-aware bound: solving an LP of {sizes['variables']:,} variables, "
            f"{sizes['rows_eq'] + sizes['rows_ub']:,} rows, {sizes['nonzeros']:,} nonzeros "
            f"(roughly {estimate_s:.0f} s, at most time_limit_s={time_limit_s:g}; cached afterwards; "
            f"flight_bound=false skips it)")


def solve_flight_bound(
    config: UAVEnvConfig,
    *,
    coarse_slots: int = 5,
    block: int | None = None,
    method: str = "lagrangian",
    time_limit_s: float = 600.0,
    cache_dir: str | os.PathLike | None = DEFAULT_CACHE_DIR,
    verbose: bool = True,
) -> dict[str, Any]:
    """The flight-aware bound with its details: {"bound", "solve_time_s", "build_time_s", "cpu_time_s"
    (build + solve, this process), "sizes", "status", "method", "cached", "coarse_slots", "block"}. block None:
    default_block; method "lagrangian" (lagrangian_solve, any size) or "highs" (solve_lp_exact, small LPs). Cached in memory and (unless cache_dir is None) as JSON in
    cache_dir, keyed by the hash of the fields in BOUND_FIELDS and the options. A config that is neither
    shipped nor cached is solved (once: another process asking for it meanwhile waits for it); with
    ``verbose`` a line says so first and a line per temperature of the Lagrangian follows."""
    if method not in ("lagrangian", "highs"):
        raise ValueError(f"method={method!r}: allowed values are 'lagrangian' or 'highs'")
    block = default_block(config, coarse_slots) if block is None else block
    key = bound_cache_key(config, coarse_slots, block, method)
    if key in _MEMORY:
        return {**_MEMORY[key], "cached": True}
    if key in shipped_bounds():
        return {**shipped_bounds()[key], "cached": True}
    if cache_dir is None:
        return _solve(config, coarse_slots, block, method, time_limit_s, verbose, key, None)
    path = Path(cache_dir) / f"{key}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    # processes that need the same bound (make -j2 figures, a figure beside evaluate.py) wait here
    # for the one solving it instead of solving it twice
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.is_file():
            result = json.loads(path.read_text())
            _MEMORY[key] = result
            return {**result, "cached": True}
        return _solve(config, coarse_slots, block, method, time_limit_s, verbose, key, path)


def _solve(config: UAVEnvConfig, coarse_slots: int, block: int, method: str, time_limit_s: float, verbose: bool,
           key: str, path: Path | None) -> dict[str, Any]:
    """Build the LP of solve_flight_bound and bound it (method "lagrangian": lagrangian_solve, certified
    by lagrangian_bound whatever the time limit left of it; "highs": solve_lp_exact); keep the result in
    memory and (path) as JSON."""
    start, cpu = time.perf_counter(), time.process_time()
    lp = build_flight_lp(config, coarse_slots, block)
    built = time.perf_counter()
    if verbose:
        print(solve_announcement(lp.sizes, time_limit_s), flush=True)
    if method == "lagrangian":
        value, _ = lagrangian_solve(lp, time_limit_s=time_limit_s, verbose=verbose)
        status = "Lagrangian bound (flow rows exact), multipliers by L-BFGS-B on its smoothing"
    else:
        value = solve_lp_exact(lp, time_limit_s, verbose)
        status = "HiGHS optimum, certified from its duals"
    solved = time.perf_counter()
    result = {"bound": value, "build_time_s": built - start, "solve_time_s": solved - built,
              "cpu_time_s": time.process_time() - cpu, "sizes": lp.sizes, "status": status, "method": method,
              "coarse_slots": coarse_slots, "block": block, "config": {f: getattr(config, f) for f in BOUND_FIELDS}}
    _MEMORY[key] = result
    if path is not None:
        dump_json(result, path)
    return {**result, "cached": False}


def flight_upper_bound(config: UAVEnvConfig, **options: Any) -> float:
    """A provable upper bound on the coverage score (mean over zones of F_m / T) of any policy.

    The LP of ``build_flight_lp``: UAV mass flows between zones at coarse times tau_j = 0, D, 2D, ...,
    T (D = ``coarse_slots``) along arcs (a, b) whose distance lower bound is at most the flight of
    tau_{j+1} - tau_j slots; a group's mass can be in zone z at tau_j only if the distance lower
    bound from its start zones is at most tau_j * step_length_m. Each slot t = 1..T is attributed
    to the nearest tau_j; Y[j, m] (slots of zone m covered among those of tau_j) is at most their
    number n_j, at most n_j times the UAV mass at tau_j that can cover m within the generous sets
    (expanded by the flight between t and tau_j), and sum_m Y[j, m] <= n_j * sum_z cap(z) mass(z).
    Objective: sum Y / (T M). The value returned is the LP's Lagrangian bound (lagrangian_bound) at
    the multipliers lagrangian_solve finds: at least the LP optimum whatever they are, so a solve cut
    short by time_limit_s is still a bound. Options: coarse_slots (5), block (default_block: masses on
    block x block squares of zones, build_flight_lp), method ("lagrangian"; "highs": SciPy's exact
    solve, small LPs), time_limit_s (600), cache_dir, verbose.
    """
    return float(solve_flight_bound(config, **options)["bound"])

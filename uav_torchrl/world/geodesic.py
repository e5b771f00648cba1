"""Geodesic (flight-path) distances between zones, around the walls.

Two 4-adjacent zones are neighbours unless a wall crosses the segment between their centres
(``motion.crosses_walls``, the env's motion rule), so a doorway is a passage; the distance is the number
of zone-to-zone moves on a shortest path (``all_pairs_hops``: SciPy's breadth-first search, the one BFS
of the package; world/zone_graph.py builds the planners' ZoneGraph on it).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from uav_torchrl.world.coverage import zone_centres_m
from uav_torchrl.world.motion import crosses_walls

__all__ = ["UNREACHABLE", "all_pairs_hops", "frontier_distance", "reachable_zones", "zone_distances", "zone_neighbours"]

UNREACHABLE = 32767  # hop count of a zone pair with no wall-free path (the int16 maximum of the env's tables)


def zone_neighbours(walls_m: torch.Tensor, area_m: float, grid_size: int) -> torch.Tensor:
    """[M, 4] long: the N, E, S, W neighbour of each zone (index row * G + col), -1 where the hall
    ends or the segment between the two zone centres touches a wall (the env's motion rule)."""
    g = grid_size
    centres = zone_centres_m(area_m, g)
    idx = torch.arange(g * g)
    row, col = idx // g, idx % g
    out = []
    for dr, dc in ((1, 0), (0, 1), (-1, 0), (0, -1)):  # (d_row, d_col): N (+y), E (+x), S, W
        r, c = row + dr, col + dc
        inside = (r >= 0) & (r < g) & (c >= 0) & (c < g)
        other = r.clamp(0, g - 1) * g + c.clamp(0, g - 1)
        blocked = crosses_walls(centres, centres[other], walls_m)
        out.append(torch.where(inside & ~blocked, other, torch.full_like(other, -1)))
    return torch.stack(out, -1)


def all_pairs_hops(neighbours: torch.Tensor, sources: list[int] | None = None) -> torch.Tensor:
    """Breadth-first distances between zones: neighbours [M, D] (-1: no edge) -> hops [M, M] float
    (or [S, M] from the zones ``sources``), ``UNREACHABLE`` where no path exists (SciPy's csgraph,
    unweighted, undirected)."""
    m = neighbours.shape[0]
    src, k = (neighbours >= 0).nonzero(as_tuple=True)
    dst = neighbours[src, k]
    graph = coo_matrix((np.ones(src.numel()), (src.numpy(), dst.numpy())), shape=(m, m)).tocsr()
    hops = shortest_path(graph, method="D", directed=False, unweighted=True, indices=sources)
    hops[~np.isfinite(hops)] = UNREACHABLE
    return torch.from_numpy(hops).float()


def zone_distances(walls_m: torch.Tensor, area_m: float, grid_size: int) -> torch.Tensor:
    """All-pairs zone distances [M, M] int16 (zone index = row * G + column) for walls [W, 4].

    NaN-padded wall rows never block. Unreachable pairs hold ``UNREACHABLE``.
    """
    walls = walls_m.cpu().float()
    walls = walls[~torch.isnan(walls).any(-1)]
    return all_pairs_hops(zone_neighbours(walls, area_m, grid_size)).to(torch.int16)


def reachable_zones(walls_m: torch.Tensor, area_m: float, grid_size: int, start_zone: int) -> torch.Tensor:
    """[M] bool: the zones with a wall-free path from zone ``start_zone``."""
    return all_pairs_hops(zone_neighbours(walls_m, area_m, grid_size), sources=[start_zone])[0] < UNREACHABLE


def frontier_distance(
    zone: torch.Tensor, uncovered: torch.Tensor, table: torch.Tensor, plan_index: torch.Tensor | None = None
) -> torch.Tensor:
    """Zone moves from each UAV's zone to the nearest uncovered zone, [B, K] float.

    zone [B, K] long, uncovered [B, M] bool, table [M, M] int16, or [P, M, M] for a pool of plans
    with plan_index [B] long. 0 where no zone is uncovered (or none is reachable).
    """
    rows = table[zone] if table.dim() == 2 else table[plan_index.reshape(-1, 1), zone]  # a copy [B, K, M]
    d = rows.masked_fill_(~uncovered[:, None, :], UNREACHABLE).amin(-1)
    return torch.where(d >= UNREACHABLE, 0, d).float()

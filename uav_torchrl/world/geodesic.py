"""Geodesic (flight-path) distances between zones, around the walls.

Two 4-adjacent zones are neighbours unless a wall crosses the segment between their centres
(``raster.wall_borders``), so a doorway is a passage; the distance is the number of zone-to-zone
moves on a shortest path (SciPy's breadth-first search).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import shortest_path

from uav_torchrl.world.raster import wall_borders

__all__ = ["COMPASS_FEATURES", "UNREACHABLE", "frontier_compass", "frontier_distance", "zone_distances"]

UNREACHABLE = 32767  # int16 marker of a zone pair with no path
COMPASS_FEATURES = 5  # frontier_compass: east, north, west, south, distance


def zone_distances(walls_m: torch.Tensor, area_m: float, grid_size: int) -> torch.Tensor:
    """All-pairs zone distances [M, M] int16 (zone index = row * G + column) for walls [W, 4].

    NaN-padded wall rows never block. Unreachable pairs hold ``UNREACHABLE``.
    """
    g = grid_size
    east, north = (b.cpu().numpy() for b in wall_borders(walls_m.cpu().float(), area_m, g))
    idx = np.arange(g * g).reshape(g, g)
    src = [idx[:, :-1][~east[:, :-1]], idx[:-1, :][~north[:-1, :]]]
    dst = [idx[:, 1:][~east[:, :-1]], idx[1:, :][~north[:-1, :]]]
    src, dst = np.concatenate(src), np.concatenate(dst)
    graph = coo_matrix((np.ones(len(src)), (src, dst)), shape=(g * g, g * g)).tocsr()
    dist = shortest_path(graph, method="D", directed=False, unweighted=True)
    dist[~np.isfinite(dist)] = UNREACHABLE
    return torch.from_numpy(dist.astype(np.int16))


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


def frontier_compass(
    zone: torch.Tensor, uncovered: torch.Tensor, table: torch.Tensor, grid_size: int,
    plan_index: torch.Tensor | None = None,
) -> torch.Tensor:
    """Which way the nearest uncovered zone lies around the walls, per UAV: [B, K, 5] in [0, 1].

    Features 0-3 are the zone to the east, north, west and south (+x, +y, -x, -y) of the UAV's:
    1 if it is one move nearer the nearest uncovered zone than the UAV's own (shortest paths on
    the zone graph, ``table``), 0.5 if as near, 0 if farther, across a wall or outside the hall.
    Feature 4 is the UAV's own distance in zone moves / (2 grid_size), at most 1 (0 when nothing
    uncovered is reachable). Arguments as in ``frontier_distance``.
    """
    g = grid_size
    col, row = zone % g, zone // g
    step = torch.tensor([1, g, -1, -g], device=zone.device)
    inside = torch.stack([col < g - 1, row < g - 1, col > 0, row > 0], -1)  # [B, K, 4]
    neighbour = torch.where(inside, zone[..., None] + step, zone[..., None])
    zones = torch.cat([zone[..., None], neighbour], -1)  # [B, K, 5]
    B, K = zone.shape
    d = frontier_distance(zones.reshape(B, K * 5), uncovered, table, plan_index).reshape(B, K, 5)
    if table.dim() == 2:
        hop = table[zone[..., None], neighbour]
    else:
        hop = table[plan_index.reshape(-1, 1, 1), zone[..., None], neighbour]
    open_ = inside & (hop == 1)  # a neighbour the UAV can fly to without crossing a wall
    nearer = (1.0 - (d[..., 1:] - d[..., :1])) / 2.0  # 1 nearer, 0.5 as near, 0 farther
    return torch.cat([torch.where(open_, nearer, 0.0), (d[..., :1] / (2 * g)).clamp(max=1.0)], -1)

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

__all__ = ["UNREACHABLE", "frontier_distance", "zone_distances"]

UNREACHABLE = 32767  # int16 marker of a zone pair with no path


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

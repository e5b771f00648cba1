"""Pure batched wall geometry on grids: legal-move masks, the zone-border map and fine wall rasters.

Every function takes walls as ``[W, 4]`` (one floor plan) or ``[B, W, 4]`` (one plan per scenario,
rows padded with NaN); a NaN row never blocks a move and never marks a cell.
"""

from __future__ import annotations

import torch

from uav_torchrl.world.coverage import _segments_meet_square, zone_centres_m
from uav_torchrl.world.motion import WallIndex, batch_walls, segments_intersect


def segments_hit_walls(start_m: torch.Tensor, end_m: torch.Tensor, walls_m: torch.Tensor | WallIndex) -> torch.Tensor:
    """Whether each closed segment start-end [..., 2] touches a wall: bool [...].

    walls [W, 4], [B, W, 4] with the points' first dim B, [B, K, W, 4] (``motion.batch_walls``; NaN
    rows never hit) or a ``WallIndex`` (segments of at most its reach_m).
    """
    if isinstance(walls_m, WallIndex):
        return walls_m.crosses(start_m, end_m)
    if walls_m.shape[-2] == 0:
        return torch.zeros(torch.broadcast_shapes(start_m.shape, end_m.shape)[:-1], dtype=torch.bool, device=start_m.device)
    walls = batch_walls(walls_m, max(start_m.dim(), end_m.dim()) - 1)
    return segments_intersect(start_m[..., None, :], end_m[..., None, :], walls[..., :2], walls[..., 2:]).any(-1)


def legal_moves(
    position_m: torch.Tensor, directions: torch.Tensor, step_length_m: float, walls_m: torch.Tensor | WallIndex, area_m: float
) -> torch.Tensor:
    """Legal-move mask [..., K, A] bool for positions [..., K, 2] and unit directions [A, 2].

    A move is legal when its segment of ``step_length_m`` stays in [0, area_m]^2 and touches no
    wall: exactly the moves ``move_uavs`` does not cancel. Hover (a zero direction) is always legal
    for a UAV that stands inside the hall and off the walls (the env never lets it stand elsewhere).
    """
    hover = (directions == 0).all(-1)  # [A]
    lead, moving = position_m.shape[:-1], (~hover).nonzero()[:, 0]  # only the moves need the wall test
    start = position_m.reshape(-1, 2).T  # [2, N]: coordinate-major, the points innermost (fast broadcasts)
    target = start[:, None, :] + (directions[moving] * step_length_m).T[:, :, None]  # [2, A', N]
    outside = (target < 0.0) | (target > area_m)
    ends = target.permute(2, 1, 0).unflatten(0, lead)  # [..., K, A', 2], a view
    hits = segments_hit_walls(position_m[..., None, :], ends, walls_m).reshape(-1, len(moving)).T  # [A', N]
    legal = torch.ones(directions.shape[0], start.shape[1], dtype=torch.bool, device=position_m.device)
    legal[moving] = ~(outside[0] | outside[1] | hits)
    return legal.T.reshape(*lead, -1)


def wall_borders(walls_m: torch.Tensor, area_m: float, grid_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Which zone borders carry a wall: (east, north), bool [..., G, G] indexed [row, column].

    east[r, c]: the segment from the centre of zone (r, c) to that of (r, c + 1) touches a wall;
    north[r, c]: the same towards (r + 1, c). The hall's outer edge is not marked (last column of
    east, last row of north are False).
    """
    g = grid_size
    centres = zone_centres_m(area_m, g).to(walls_m.device).reshape(g, g, 2)
    lead = walls_m.shape[:-2]
    c = centres.expand(*lead, g, g, 2)
    east = torch.zeros(*lead, g, g, dtype=torch.bool, device=walls_m.device)
    north = torch.zeros_like(east)
    east[..., :, :-1] = segments_hit_walls(c[..., :, :-1, :], c[..., :, 1:, :], walls_m)
    north[..., :-1, :] = segments_hit_walls(c[..., :-1, :, :], c[..., 1:, :, :], walls_m)
    return east, north


def rasterise_walls(walls_m: torch.Tensor, area_m: float, grid_size: int) -> torch.Tensor:
    """The ``map`` observation's wall channel, [..., G, G] float (row = y zone, column = x zone).

    Walls run along zone borders, so a zone-sized pixel cannot hold them: each zone encodes its
    own east and north border, value (east + 2 north) / 3 in {0, 1/3, 2/3, 1}. Two 4-adjacent zones
    are separated by a wall exactly when the segment between their centres touches one; a doorway
    is an unmarked border.
    """
    east, north = wall_borders(walls_m, area_m, grid_size)
    return (east.float() + 2.0 * north.float()) / 3.0


def decode_wall_borders(raster: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of ``rasterise_walls``: (east, north) bool [..., G, G]."""
    code = torch.round(raster * 3.0).long()
    return (code % 2) == 1, code >= 2


def wall_cells(walls_m: torch.Tensor, area_m: float, cell_m: float) -> torch.Tensor:
    """Fine wall raster [..., N, N] float, N = area_m / cell_m + 1, indexed [row (y), column (x)].

    Cell (i, j) is the closed square of side cell_m centred at (j cell_m, i cell_m): cells are
    centred on the grid lines, so walls along zone borders (multiples of cell_m) run through cell
    centres, one cell thick, and a doorway of d cells between wall ends shows d - 1 open cells.
    1 where a wall or the hall's outer edge passes through the cell.
    """
    n = int(round(area_m / cell_m)) + 1
    axis = torch.arange(n, dtype=torch.float32, device=walls_m.device) * cell_m
    yy, xx = torch.meshgrid(axis, axis, indexing="ij")
    centre = torch.stack([xx, yy], -1)  # [N, N, 2]
    lo, hi = centre - 0.5 * cell_m, centre + 0.5 * cell_m
    edge = torch.tensor(
        [[0.0, 0.0, area_m, 0.0], [area_m, 0.0, area_m, area_m], [0.0, area_m, area_m, area_m], [0.0, 0.0, 0.0, area_m]],
        device=walls_m.device,
    )
    lead = walls_m.shape[:-2]
    walls = torch.cat([walls_m, edge.expand(*lead, 4, 4)], -2)  # [..., W + 4, 4]
    w = walls.reshape(*lead, 1, 1, walls.shape[-2], 4)
    hit = _segments_meet_square(w[..., :2], w[..., 2:], lo[..., None, :], hi[..., None, :]).any(-1)
    return hit.float()

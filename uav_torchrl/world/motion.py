"""UAV motion on the floor plan: action directions, wall and boundary checks."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch

ACTION_NAMES_9 = ("hover", "north", "east", "south", "west", "north-east", "south-east", "south-west", "north-west")


def action_directions(num_actions: int) -> torch.Tensor:
    """Unit direction (dx, dy) of each action: [A, 2]. 0 hover, 1 N (+y), 2 E (+x), 3 S, 4 W, 5-8 diagonals."""
    s = 1.0 / math.sqrt(2.0)
    table = [(0, 0), (0, 1), (1, 0), (0, -1), (-1, 0), (s, s), (s, -s), (-s, -s), (-s, s)]
    if num_actions not in (5, 9):
        raise ValueError(f"num_actions={num_actions!r}: allowed values are 5 or 9")
    return torch.tensor(table[:num_actions], dtype=torch.float32)


def _orientation(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """Signed area of (a, b, c), [..., 2] -> [...]."""
    return _orientation_xy(a[..., 0], a[..., 1], b[..., 0], b[..., 1], c[..., 0], c[..., 1])


def _orientation_xy(ax, ay, bx, by, cx, cy) -> torch.Tensor:
    """Signed area of (a, b, c) from coordinate tensors (broadcast)."""
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def _intersect_xy(p0x, p0y, p1x, p1y, q0x, q0y, q1x, q1y) -> torch.Tensor:
    """segments_intersect on coordinate tensors (broadcast): the same operations, so the same bits,
    in whatever memory layout the caller picks (``WallIndex`` puts the points innermost)."""
    o1, o2 = _orientation_xy(p0x, p0y, p1x, p1y, q0x, q0y), _orientation_xy(p0x, p0y, p1x, p1y, q1x, q1y)
    o3, o4 = _orientation_xy(q0x, q0y, q1x, q1y, p0x, p0y), _orientation_xy(q0x, q0y, q1x, q1y, p1x, p1y)
    boxes_overlap = (
        (torch.minimum(p0x, p1x) <= torch.maximum(q0x, q1x))
        & (torch.minimum(q0x, q1x) <= torch.maximum(p0x, p1x))
        & (torch.minimum(p0y, p1y) <= torch.maximum(q0y, q1y))
        & (torch.minimum(q0y, q1y) <= torch.maximum(p0y, p1y))
    )
    return (o1 * o2 <= 0) & (o3 * o4 <= 0) & boxes_overlap


def segments_intersect(p0: torch.Tensor, p1: torch.Tensor, q0: torch.Tensor, q1: torch.Tensor) -> torch.Tensor:
    """Whether closed segments p0-p1 and q0-q1 touch or cross (broadcast over [..., 2]). Touching counts."""
    return _intersect_xy(p0[..., 0], p0[..., 1], p1[..., 0], p1[..., 1], q0[..., 0], q0[..., 1], q1[..., 0], q1[..., 1])


def batch_walls(walls_m: torch.Tensor, batch_ndim: int) -> torch.Tensor:
    """Walls shaped to broadcast against points [*L, ..., 2] with ``batch_ndim`` leading dims.

    walls [*L, W, 4] with L a prefix of the points' leading dims (NaN-padded rows): [W, 4] is one
    plan for all points, [B, W, 4] one plan per scenario, [B, K, W, 4] walls per UAV; they become
    [*L, 1, ..., 1, W, 4] so that the points of L-index l meet the walls of l only.
    """
    lead = walls_m.shape[:-2]
    if walls_m.dim() < 2 or walls_m.shape[-1] != 4 or len(lead) > batch_ndim:
        raise ValueError(f"walls_m has shape {tuple(walls_m.shape)}: expected [W, 4], [B, W, 4] or [B, K, W, 4]")
    return walls_m.reshape(*lead, *([1] * (batch_ndim - len(lead))), walls_m.shape[-2], 4)


def near_wall_index(walls_m: torch.Tensor, area_m: float, grid_size: int, reach_m: float) -> torch.Tensor:
    """For each plan and zone, the walls that a move of at most ``reach_m`` from anywhere in the zone
    could touch: walls [P, W, 4] (NaN-padded) -> index [P, M, Wn] long into the walls, padded with W.

    A wall touching a segment of length <= reach_m that starts in zone z comes within reach_m of
    the start, hence within reach_m + half the zone diagonal of z's centre: exactly those are kept,
    so testing a move against its zone's walls gives the same answer as testing all walls.
    """
    p, w, _ = walls_m.shape
    zone_m = area_m / grid_size
    c = (torch.arange(grid_size, dtype=walls_m.dtype, device=walls_m.device) + 0.5) * zone_m
    row, col = torch.meshgrid(c, c, indexing="ij")
    centres = torch.stack([col.reshape(-1), row.reshape(-1)], -1)  # [M, 2], zone index row * G + col
    limit_m = reach_m + 0.5 * math.sqrt(2.0) * zone_m + 1e-3 * zone_m
    near = point_segment_distance_m(centres[None].expand(p, -1, -1), walls_m) <= limit_m  # [P, M, W] (NaN: False)
    width = max(1, int(near.sum(-1).max()))
    order = torch.argsort((~near).to(torch.int8), dim=-1, stable=True)[..., :width]  # near walls first
    kept = torch.gather(near, -1, order)
    return torch.where(kept, order, torch.full_like(order, w))


@dataclass(frozen=True)
class WallIndex:
    """The walls near each zone of each plan, built once per plan (``wall_index``): a segment of at
    most ``reach_m`` that starts in zone z of plan p can only touch the walls listed for (p, z).

    zone_walls_m [P M, Wn, 4]: the near walls of each (plan, zone), row p M + row G + col,
    NaN-padded. ``plan_index`` [B] long: the plan of each scenario (the points' first dim), None for
    one plan. Every wall function of ``world`` (``crosses_walls``, ``segments_hit_walls``,
    ``legal_moves``, ``move_by``, ``move_uavs``, ``clip_move``, ``first_wall_hit_fraction``) takes one
    in place of walls_m, for segments of at most reach_m.
    """

    zone_walls_m: torch.Tensor
    zone_m: float
    grid_size: int
    reach_m: float
    plan_index: torch.Tensor | None = None

    def for_plans(self, plan_index: torch.Tensor | None) -> "WallIndex":
        """The same index, read with plan plan_index[b] ([B] long) for scenario b."""
        return replace(self, plan_index=plan_index)

    def _zones(self, start_m: torch.Tensor) -> torch.Tensor:
        """Row of zone_walls_m [N] of every start point [*S, 2] (N = prod S; S[0] = B with plans)."""
        cell = (start_m / self.zone_m).floor().long().clamp(0, self.grid_size - 1)  # as world.zone_of
        zone = cell[..., 1] * self.grid_size + cell[..., 0]
        if self.plan_index is not None:
            zone = zone + self.plan_index.reshape(-1, *([1] * (zone.dim() - 1))) * self.grid_size**2
        return zone.reshape(-1)

    def near(self, start_m: torch.Tensor) -> torch.Tensor:
        """The walls near each start point [*S, 2]: [*S, Wn, 4] (NaN-padded)."""
        return self.zone_walls_m.index_select(0, self._zones(start_m)).reshape(*start_m.shape[:-1], -1, 4)

    def crosses(self, start_m: torch.Tensor, end_m: torch.Tensor) -> torch.Tensor:
        """crosses_walls against the near walls only: start [*L, 1, ..., 1, 2], end [*L, *R, 2] ->
        bool [*L, *R]. Each start's walls are gathered once, and the points are laid out innermost
        (coordinate-major [.., R, N]), so every operation runs over contiguous memory. On the CPU
        only the starts whose zone lists a wall are tested (one host sync; most zones list none)."""
        shape = torch.broadcast_shapes(start_m.shape, end_m.shape)[:-1]
        start_m = start_m.reshape(*([1] * (len(shape) + 1 - start_m.dim())), *start_m.shape)
        n = len(shape)
        while n > 0 and start_m.shape[n - 1] == 1 and shape[n - 1] != 1:
            n -= 1  # start's trailing broadcast dims (the moves of one UAV)
        lead = shape[:n]
        start_m = start_m.reshape(*start_m.shape[:n], 2).expand(*lead, 2)
        zones = self._zones(start_m)  # [N]
        starts, ends = start_m.reshape(-1, 2), end_m.expand(*shape, 2).reshape(len(zones), -1, 2)  # [N, 2], [N, R, 2]
        hit = torch.zeros(ends.shape[:-1], dtype=torch.bool, device=ends.device)  # [N, R]
        if self.zone_walls_m.shape[1] == 0:
            return hit.reshape(shape)
        keep = None
        if not zones.is_cuda:
            keep = (~torch.isnan(self.zone_walls_m[:, 0, 0]))[zones].nonzero()[:, 0]  # near walls come first
            starts, ends, zones = starts[keep], ends[keep], zones[keep]
        s, e = starts.T.contiguous(), ends.permute(2, 1, 0).contiguous()  # [2, N], [2, R, N]
        w = self.zone_walls_m.index_select(0, zones).permute(2, 1, 0).contiguous()[:, :, None]  # [4, Wn, 1, N]
        tested = _intersect_xy(s[0], s[1], e[0], e[1], w[0], w[1], w[2], w[3]).any(0).T  # [N, R]
        if keep is None:
            return tested.reshape(shape)
        hit[keep] = tested
        return hit.reshape(shape)


def wall_index(walls_m: torch.Tensor, area_m: float, grid_size: int, reach_m: float) -> WallIndex:
    """WallIndex of one plan [W, 4] or of a pool [P, W, 4] (NaN-padded), for segments of at most
    reach_m (``near_wall_index``: exact, the index gives the same answers as all the walls)."""
    plans = walls_m if walls_m.dim() == 3 else walls_m[None]
    near = near_wall_index(plans, area_m, grid_size, reach_m)  # [P, M, Wn] into W + 1 rows
    padded = torch.cat([plans, torch.full_like(plans[:, :1], float("nan"))], 1)  # row W: padding
    zone_walls = padded[torch.arange(len(plans), device=plans.device)[:, None, None], near]  # [P, M, Wn, 4]
    return WallIndex(zone_walls.flatten(0, 1).contiguous(), area_m / grid_size, grid_size, float(reach_m))


def crosses_walls(start_m: torch.Tensor, end_m: torch.Tensor, walls_m: torch.Tensor | WallIndex) -> torch.Tensor:
    """Whether the segment start-end touches any wall: [..., 2] x2 -> bool [...].

    walls_m [W, 4], [B, W, 4] (one plan per scenario, B the points' first dim) or [B, K, W, 4]
    (see ``batch_walls``), or a WallIndex; NaN rows (padding) compare False everywhere, so they
    never block.
    """
    if isinstance(walls_m, WallIndex):
        return walls_m.crosses(start_m, end_m)
    if walls_m.shape[-2] == 0:
        return torch.zeros(start_m.shape[:-1], dtype=torch.bool, device=start_m.device)
    walls = batch_walls(walls_m, start_m.dim() - 1)
    q0, q1 = walls[..., :2], walls[..., 2:]
    return segments_intersect(start_m[..., None, :], end_m[..., None, :], q0, q1).any(-1)


def move_uavs(
    position_m: torch.Tensor,
    action: torch.Tensor,
    directions: torch.Tensor,
    step_length_m: float,
    walls_m: torch.Tensor | WallIndex,
    area_m: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Apply one decision slot of discrete moves: position [..., K, 2], action [..., K] long.

    A move of ``step_length_m`` along the action's direction that would leave [0, area_m]^2 or
    touch a wall (checked as a segment, however long) is cancelled: the UAV hovers and is flagged.
    Returns (new_position_m [..., K, 2], crashed [..., K] bool, flown_m [..., K]).
    """
    return move_by(position_m, directions[action] * step_length_m, walls_m, area_m)


def continuous_displacement_m(action: torch.Tensor, step_length_m: float) -> torch.Tensor:
    """Continuous action [..., K, 2] = (direction in [-pi, pi) rad, fraction in [0, 1] of the
    maximum move) -> displacement [..., K, 2] in metres."""
    length_m = action[..., 1] * step_length_m
    return torch.stack([length_m * torch.cos(action[..., 0]), length_m * torch.sin(action[..., 0])], dim=-1)


def move_by(
    position_m: torch.Tensor, displacement_m: torch.Tensor, walls_m: torch.Tensor | WallIndex, area_m: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Move every UAV by displacement [..., K, 2] unless the segment leaves the area or touches a wall.

    Returns (new_position_m [..., K, 2], crashed [..., K] bool, flown_m [..., K]).
    """
    target = position_m + displacement_m
    outside = ((target < 0.0) | (target > area_m)).any(-1)
    length_m = torch.linalg.vector_norm(displacement_m, dim=-1)
    crashed = outside | crosses_walls(position_m, target, walls_m)
    moving = (length_m > 0) & ~crashed
    new_position = torch.where(moving[..., None], target, position_m)
    return new_position, crashed, torch.where(moving, length_m, torch.zeros_like(length_m))


def _cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """z of the 2-D cross product, [..., 2] x [..., 2] -> [...]."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def first_wall_hit_fraction(start_m: torch.Tensor, end_m: torch.Tensor, walls_m: torch.Tensor | WallIndex) -> torch.Tensor:
    """Fraction t in [0, 1] of the segment start-end at which it first touches a wall, inf if none.

    start_m, end_m [..., 2], walls as in ``crosses_walls`` -> [...]. A segment collinear with a wall and touching
    it counts as touching at t = 0 (the move is blocked from its start).
    """
    if isinstance(walls_m, WallIndex):
        walls_m = walls_m.near(start_m)  # [..., Wn, 4]
    if walls_m.shape[-2] == 0:
        return torch.full(start_m.shape[:-1], math.inf, device=start_m.device, dtype=start_m.dtype)
    walls = batch_walls(walls_m, start_m.dim() - 1)
    p, r = start_m[..., None, :], (end_m - start_m)[..., None, :]  # [..., 1, 2]
    q0, s = walls[..., :2], walls[..., 2:] - walls[..., :2]  # [..., W, 2]
    qp = q0 - p  # [..., W, 2]
    denom = _cross(r, s)
    safe = torch.where(denom == 0, torch.ones_like(denom), denom)
    t, u = _cross(qp, s) / safe, _cross(qp, r) / safe
    crossing = (denom != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    touching = segments_intersect(p, p + r, q0, q0 + s)
    hit_t = torch.where(crossing, t, torch.where(touching & (denom == 0), torch.zeros_like(t), math.inf))
    return hit_t.amin(-1)


def border_hit_fraction(start_m: torch.Tensor, displacement_m: torch.Tensor, area_m: float) -> torch.Tensor:
    """Fraction of the displacement [..., 2] after which a UAV at start [..., 2] reaches the border of
    [0, area_m]^2, inf if the full move stays inside -> [...]."""
    room = torch.where(displacement_m > 0, area_m - start_m, start_m)  # distance to the border ahead, per axis
    speed = displacement_m.abs()
    t = torch.where(speed > 0, room / speed.clamp_min(torch.finfo(speed.dtype).tiny), torch.full_like(speed, math.inf))
    t = t.amin(-1)
    return torch.where(t < 1, t, torch.full_like(t, math.inf))


def clip_move(
    position_m: torch.Tensor, displacement_m: torch.Tensor, walls_m: torch.Tensor | WallIndex, area_m: float,
    margin_m: float = 0.5,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Move every UAV by displacement [..., K, 2], cut short ``margin_m`` before the first wall or
    border on its path (the "clip" wall rule; ``move_by`` cancels such a move instead).

    A cut move is flagged (the UAV hit the wall or border). Returns (new_position_m [..., K, 2],
    hit [..., K] bool, flown_m [..., K]).
    """
    target = position_m + displacement_m
    length_m = torch.linalg.vector_norm(displacement_m, dim=-1)
    t_hit = torch.minimum(first_wall_hit_fraction(position_m, target, walls_m),
                          border_hit_fraction(position_m, displacement_m, area_m))
    hit = torch.isfinite(t_hit)
    flown_m = torch.where(hit, (t_hit * length_m - margin_m).clamp_min(0.0), length_m)
    unit = displacement_m / length_m.clamp_min(1e-12)[..., None]
    new_position = position_m + unit * flown_m[..., None]
    # numerical safety: a cut path that still touches a wall (grazing, collinear) is cancelled
    bad = hit & crosses_walls(position_m, new_position, walls_m)
    new_position = torch.where(bad[..., None], position_m, new_position)
    return new_position, hit, torch.where(bad, torch.zeros_like(flown_m), flown_m)


def point_segment_distance_m(point_m: torch.Tensor, walls_m: torch.Tensor) -> torch.Tensor:
    """Distance from points [..., 2] to every segment: [..., W]. walls_m [W, 4], or [B, W, 4] with
    B the points' first dim (NaN-padded rows give NaN, which compares False)."""
    if walls_m.dim() == 3:
        walls_m = walls_m.reshape(walls_m.shape[0], *([1] * (point_m.dim() - 2)), *walls_m.shape[1:])
    a, b = walls_m[..., :2], walls_m[..., 2:]
    ab = b - a
    t = (((point_m[..., None, :] - a) * ab).sum(-1) / (ab * ab).sum(-1)).clamp(0.0, 1.0)
    nearest = a + t[..., None] * ab
    return torch.linalg.vector_norm(point_m[..., None, :] - nearest, dim=-1)

"""Zones and coverage metrics (docs/design.md, metrics; paper eq. 15).

Zone m is covered at a slot iff some UAV with a working link (SINR >= threshold) is within
horizontal distance R_c of the zone centre and no wall cuts the line between them. Zones are
indexed m = row * G + column, row the y zone and column the x zone.

Only the zones in a window of radius R_c around each UAV are examined, so a step costs
B * K * window, not B * K * M. Visibility is precomputed once per floor plan for each (UAV zone,
window zone) pair: where it is the same from every point of the UAV's zone (no wall and no
shadow edge of a wall end passes through that zone's interior) the table holds it; the few
remaining "ambiguous" pairs are tested exactly, segment against walls, at every step.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import torch

from uav_torchrl.world.motion import crosses_walls, segments_intersect


@dataclass(frozen=True)
class CoverageTable:
    """Static, per-floor-plan data. offsets [O, 2] (d_column, d_row) in zones; visible and
    ambiguous [M, O] bool (visibility from the centre of the UAV's zone; whether it can differ
    elsewhere in that zone); walls_m [W, 4].

    A stacked table (``stack_coverage_tables``) holds P plans: visible and ambiguous [P, M, O],
    walls_m [P, W, 4] NaN-padded; the coverage functions then take each scenario's ``plan_index``.
    """

    grid_size: int
    zone_m: float
    coverage_range_m: float
    offsets: torch.Tensor
    visible: torch.Tensor
    ambiguous: torch.Tensor
    walls_m: torch.Tensor

    @property
    def stacked(self) -> bool:
        return self.visible.dim() == 3

    def to(self, device: torch.device | str) -> "CoverageTable":
        return CoverageTable(
            self.grid_size, self.zone_m, self.coverage_range_m, self.offsets.to(device), self.visible.to(device),
            self.ambiguous.to(device), self.walls_m.to(device),
        )


def zone_centres_m(area_m: float, grid_size: int) -> torch.Tensor:
    """Centres of the M = G^2 zones, [M, 2] (x, y) in metres, in zone-index order."""
    zone_m = area_m / grid_size
    c = (torch.arange(grid_size, dtype=torch.float32) + 0.5) * zone_m
    row, col = torch.meshgrid(c, c, indexing="ij")
    return torch.stack([col.reshape(-1), row.reshape(-1)], dim=-1)


def zone_of(position_m: torch.Tensor, zone_m: float, grid_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(column, row) of the zone holding each position [..., 2]: two long tensors [...]."""
    cell = (position_m / zone_m).floor().long().clamp(0, grid_size - 1)
    return cell[..., 0], cell[..., 1]


def coverage_table(walls_m: torch.Tensor, area_m: float, grid_size: int, coverage_range_m: float) -> CoverageTable:
    """Precompute the window offsets that can fall within R_c and their wall visibility (cached)."""
    key = (tuple(map(tuple, walls_m.tolist())), float(area_m), int(grid_size), float(coverage_range_m))
    return _coverage_table(*key)


@functools.lru_cache(maxsize=32)
def _coverage_table(walls: tuple, area_m: float, grid_size: int, coverage_range_m: float) -> CoverageTable:
    walls_m = torch.tensor(walls, dtype=torch.float32).reshape(-1, 4)
    zone_m = area_m / grid_size
    radius = min(grid_size - 1, int(math.ceil(coverage_range_m / zone_m + 0.5)))
    d = torch.arange(-radius, radius + 1)
    dy, dx = torch.meshgrid(d, d, indexing="ij")
    offsets = torch.stack([dx.reshape(-1), dy.reshape(-1)], dim=-1)
    # keep offsets whose zone centre can be within R_c of some point of the UAV's own zone
    gap = (offsets.abs().float() - 0.5).clamp_min(0.0) * zone_m
    offsets = offsets[(gap * gap).sum(-1) <= coverage_range_m**2]
    centres = zone_centres_m(area_m, grid_size)  # [M, 2]
    col, row = zone_of(centres, zone_m, grid_size)
    tcol, trow = col[:, None] + offsets[:, 0], row[:, None] + offsets[:, 1]  # [M, O]
    inside = (tcol >= 0) & (tcol < grid_size) & (trow >= 0) & (trow < grid_size)
    target = (torch.stack([tcol, trow], -1).float() + 0.5) * zone_m
    blocked = crosses_walls(centres[:, None, :].expand_as(target), target, walls_m)
    ambiguous = inside & _visibility_may_vary(walls_m, centres, target, zone_m, area_m)
    return CoverageTable(grid_size, zone_m, float(coverage_range_m), offsets, inside & ~blocked, ambiguous, walls_m)


def stack_coverage_tables(tables: list[CoverageTable]) -> CoverageTable:
    """One table for P plans on the same grid and range: visible / ambiguous [P, M, O], walls [P, W, 4] (NaN pad)."""
    first = tables[0]
    for t in tables[1:]:
        if (t.grid_size, t.zone_m, t.coverage_range_m) != (first.grid_size, first.zone_m, first.coverage_range_m):
            raise ValueError("stack_coverage_tables: every table must share grid_size, zone_m and coverage_range_m")
    width = max([t.walls_m.shape[0] for t in tables] + [1])
    walls = torch.full((len(tables), width, 4), float("nan"), dtype=first.walls_m.dtype)
    for i, t in enumerate(tables):
        walls[i, : t.walls_m.shape[0]] = t.walls_m
    return CoverageTable(
        first.grid_size, first.zone_m, first.coverage_range_m, first.offsets,
        torch.stack([t.visible for t in tables]), torch.stack([t.ambiguous for t in tables]), walls,
    )


def _segments_meet_square(start: torch.Tensor, end: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Whether segments [..., 2] meet the closed axis-aligned squares [lo, hi] ([..., 2] each)."""
    corners = [lo, torch.stack([hi[..., 0], lo[..., 1]], -1), hi, torch.stack([lo[..., 0], hi[..., 1]], -1)]
    hit = ((start >= lo) & (start <= hi)).all(-1)
    for a, b in zip(corners, corners[1:] + corners[:1]):
        hit = hit | segments_intersect(start, end, a, b)
    return hit


def _visibility_may_vary(walls_m, centres, target, zone_m, area_m) -> torch.Tensor:
    """[M, O]: can visibility of window zone centre ``target`` differ between points of zone m?

    The points of a zone from which a wall hides a target form the wall's shadow, bounded by the
    wall and by the two rays from its ends away from the target. Visibility is uniform over the
    zone's interior unless one of these boundaries enters it (tested against the zone shrunk by
    1e-4 of its width, so walls and rays running along zone borders do not count).
    """
    m, o = target.shape[:2]
    if walls_m.shape[0] == 0:
        return torch.zeros(m, o, dtype=torch.bool)
    shrink = 1e-4 * zone_m
    lo = centres - 0.5 * zone_m + shrink  # [M, 2]
    hi = centres + 0.5 * zone_m - shrink
    wall_inside = _segments_meet_square(
        walls_m[:, None, :2], walls_m[:, None, 2:], lo[None], hi[None]
    ).any(0)  # [M]: a wall passes through the zone's interior
    ends = torch.cat([walls_m[:, :2], walls_m[:, 2:]])  # [E, 2]
    # A shadow ray from end e (away from target t) enters zone m at p only if e lies on the segment
    # p-t, so |e - c_m| <= |c_m - t| + 2 * half-diagonal: only those (end, zone) pairs are tested.
    half_diagonal = 0.5 * math.sqrt(2.0) * zone_m
    reach_m = float(torch.linalg.vector_norm(target - centres[:, None, :], dim=-1).max()) + 2.0 * half_diagonal + 1e-3 * zone_m
    near = torch.cdist(ends, centres) <= reach_m  # [E, M]
    end_idx, zone_idx = near.nonzero(as_tuple=True)
    hits = torch.zeros(m, o, dtype=torch.int32)
    for start in range(0, end_idx.numel(), 4096):  # bounded memory: [chunk, O, 2] at a time
        e, z = end_idx[start : start + 4096], zone_idx[start : start + 4096]
        end = ends[e][:, None, :]
        away = end - target[z]  # [N, O, 2]
        far = end + away * (4.0 * area_m / torch.linalg.vector_norm(away, dim=-1, keepdim=True).clamp_min(1e-9))
        ray = _segments_meet_square(end.expand_as(far), far, lo[z][:, None], hi[z][:, None])  # [N, O]
        hits.index_add_(0, z, ray.to(torch.int32))
    return wall_inside[:, None] | (hits > 0)


def covering_mask(
    position_m: torch.Tensor, link_ok: torch.Tensor, table: CoverageTable, plan_index: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Which window zone each UAV covers: position [..., K, 2], link_ok [..., K] bool; for a stacked
    table, plan_index [...] long (each scenario's plan).

    Returns (covers [..., K, O] bool, zone [..., K, O] long, with M where the UAV does not cover it).
    """
    g, z = table.grid_size, table.zone_m
    col, row = zone_of(position_m, z, g)  # [..., K]
    own = row * g + col
    # offset of the UAV from its own zone centre, then from each window zone centre
    fx = (col.to(position_m.dtype) + 0.5) * z - position_m[..., 0]
    fy = (row.to(position_m.dtype) + 0.5) * z - position_m[..., 1]
    offsets_m = (table.offsets.to(position_m.dtype) * z).T.contiguous()  # [2, O]: contiguous rows broadcast fast
    dist_sq = (offsets_m[0] + fx[..., None]).square() + (offsets_m[1] + fy[..., None]).square()
    if table.stacked:
        if plan_index is None:
            raise ValueError("covering_mask: a stacked CoverageTable needs plan_index (one plan per scenario)")
        plan = plan_index[..., None].expand_as(own)
        visible, ambiguous = table.visible[plan, own], table.ambiguous[plan, own]
    else:
        visible, ambiguous = table.visible[own], table.ambiguous[own]
    exact = ambiguous.nonzero(as_tuple=True)  # the few pairs whose visibility needs a test
    if exact[0].numel():
        uav = position_m[exact[:-1]]
        target = uav + torch.stack([offsets_m[0, exact[-1]] + fx[exact[:-1]], offsets_m[1, exact[-1]] + fy[exact[:-1]]], -1)
        walls = table.walls_m[plan[exact[:-1]]] if table.stacked else table.walls_m  # [N, W, 4] or [W, 4]
        visible = visible.index_put(exact, ~crosses_walls(uav, target, walls))
    covers = visible & (dist_sq <= table.coverage_range_m**2) & link_ok[..., None]
    zone = own[..., None] + (table.offsets[:, 1] * g + table.offsets[:, 0])
    return covers, torch.where(covers, zone, g * g)


def covered_zones(
    position_m: torch.Tensor,
    link_ok: torch.Tensor,
    table: CoverageTable,
    share: bool = True,
    plan_index: torch.Tensor | None = None,
    marginal: bool = False,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Zones covered this slot and each UAV's share of them.

    position_m [B, K, 2], link_ok [B, K], plan_index [B] long for a stacked table. Returns (covered [B, M] bool, share [B, K] float: the sum
    over the zones a UAV covers of 1 / (number of UAVs covering that zone), so the shares add up to
    the number of covered zones; None when ``share`` is False).
    marginal=True: the second output is instead each UAV's marginal contribution [B, K], the team's
    covered zones with it minus without it = the zones it covers that no other UAV covers.
    """
    covers, zone = covering_mask(position_m, link_ok, table, plan_index)
    batch = position_m.shape[0]
    m = table.grid_size**2
    count = torch.zeros(batch, m + 1, device=position_m.device, dtype=position_m.dtype)
    count.scatter_add_(1, zone.reshape(batch, -1), covers.reshape(batch, -1).to(count.dtype))
    if not share:
        return count[:, :m] > 0, None
    coverers = torch.gather(count, 1, zone.reshape(batch, -1)).reshape(zone.shape)
    if marginal:
        return count[:, :m] > 0, (covers & (coverers == 1)).sum(-1).to(position_m.dtype)
    return count[:, :m] > 0, (covers / coverers.clamp_min(1.0)).sum(-1)


def jain_fairness(score: torch.Tensor) -> torch.Tensor:
    """Jain's index (sum r)^2 / (M sum r^2) over the last dim; 0 where every r is 0. [..., M] -> [...]."""
    total_sq = score.sum(-1).square()
    denom = score.shape[-1] * score.square().sum(-1)
    return torch.where(denom > 0, total_sq / denom.clamp_min(torch.finfo(score.dtype).tiny), torch.zeros_like(denom))

"""Egocentric views for ``observation="local"`` as pure batched functions, and the replay transform.

Both views are functions of a compact scenario state (every UAV's position, F_m, t, the link map
and the floor plan's index in a pool), so a replay buffer can store that state once per scenario
and rebuild the K views of each frame when it is sampled (``RebuildViews``). The layout and the
channels are documented in docs/environment.md.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torchrl.envs import Transform

from uav_torchrl.envs import views_c
from uav_torchrl.world.raster import wall_cells

FINE_CHANNELS = ("walls", "other_uavs", "not_covered")
COARSE_CHANNELS = ("walls", "other_uavs", "coverage_so_far", "not_covered", "link_map")
VIEW_KEYS = (("agents", "view"), ("agents", "view_coarse"))
STATE_KEYS = ("covered_count", "steps", "link_map", "plan_index", ("agents", "position_m"))
SINR_LOW_DB, SINR_HIGH_DB = -20.0, 30.0  # the per-UAV SINR scalar: clamp to this range, map to [0, 1]


@dataclass(frozen=True)
class ViewTables:
    """Static data of the views for a pool of P floor plans (built once by ``view_tables``).

    fine_walls [P, (N + 2h) (N + 2h)] uint8: each plan's fine wall raster (N = area / cell + 1 cells
    per side) padded with h = S // 2 outside cells (all 1) on every side.
    coarse_walls [P, G + p + 1, p, mx]: the coarse walls channel laid out as the coarse grid of
    ``local_views`` (row q + 1, q = u + p // 2, for the cell centred on zone row u; first and last rows: outside;
    column X = u + H at (X % p, X // p), H = (Sc // 2) p).
    """

    area_m: float
    zone_m: float
    grid_size: int
    cell_m: float
    view_size: int
    coarse_size: int
    pool: int
    num_uavs: int
    fine_cells: int  # N: fine cells per side
    fine_walls: torch.Tensor
    coarse_walls: torch.Tensor
    box_rows: torch.Tensor  # [G + p - 1, G] 0/1: coarse grid row q sums zone rows q - p + 1 ... q (centred on u = q - p // 2)
    box_cols: torch.Tensor  # [G, p W] 0/1: the zone columns summed by the stored coarse columns (X % p, m0 + w), X = u + H
    box_first: int  # m0: the first stored column block X // p that can hold a zone (the others are 0)
    pack_scales: tuple[float, float] | None  # (s_c, s_u): see _pack_scales
    # local_views' grids, kept between calls (see _grids); keyed by (scenarios, dtype, device, thread)
    grids: dict = field(default_factory=dict, compare=False, repr=False)

    def to(self, device: torch.device | str) -> "ViewTables":
        names = ("fine_walls", "coarse_walls", "box_rows", "box_cols")
        moved = {k: getattr(self, k).to(device) for k in names}
        return ViewTables(**{**{k: v for k, v in self.__dict__.items() if k != "grids"}, **moved})


def _pack_scales(pool: int, num_uavs: int) -> tuple[float, float] | None:
    """Scales (s_c, s_u) that pack a zone's UAV count c, not-covered flag u and doubled link value
    2 l into one value s_c c + s_u u + 2 l whose p x p box sums stay exact float32 integers (below
    2^24) and unpack exactly: powers of 2 above the largest box sum of the lower terms (2 p^2, then
    p^2 more). None where the K UAVs do not fit: local_views then sums the three one by one."""
    s_u = 2 ** math.ceil(math.log2(2 * pool * pool + 1))
    s_c = s_u * 2 ** math.ceil(math.log2(pool * pool + 1))
    return (float(s_c), float(s_u)) if s_c * (num_uavs + 1) <= 2**24 else None


def view_tables(walls_m: torch.Tensor, config) -> ViewTables:
    """ViewTables for the plans walls_m [P, W, 4] (NaN-padded rows) or one plan [W, 4]; ``config`` is a
    UAVEnvConfig (area_m, grid_size, view_size, view_cell_m, coarse_view_size, coarse_cell_m, num_uavs)."""
    walls = (walls_m if walls_m.dim() == 3 else walls_m[None]).float().cpu()
    g, cell, s, sc = config.grid_size, config.view_cell_m, config.view_size, config.coarse_view_size
    zone = config.area_m / g
    per_zone = int(round(zone / cell))  # fine cells per zone (validated integer)
    pool = int(round(config.coarse_cell_m / zone))  # zones per coarse cell (validated odd)
    fine = wall_cells(walls, config.area_m, cell)  # [P, N, N]
    n, h = fine.shape[-1], s // 2
    fine_walls = F.pad(fine, (h, h, h, h), value=1.0)  # [P, N + 2h, N + 2h]
    # coarse walls: the coarse cell centred on zone u covers fine cells r (u - p // 2) ... r (u + p // 2 + 1)
    big_h = (sc // 2) * pool
    pad = per_zone * (big_h + pool // 2)
    padded = F.pad(fine, (pad, pad, pad, pad), value=1.0)
    integral = F.pad(padded.cumsum(-1).cumsum(-2), (1, 0, 1, 0))  # I[a, b] = sum of padded[:a, :b]
    u = torch.arange(-big_h, g + big_h)
    lo = per_zone * (u - pool // 2) + pad
    hi = per_zone * (u + pool // 2 + 1) + pad + 1  # exclusive
    box = integral[:, hi][:, :, hi] - integral[:, lo][:, :, hi] - integral[:, hi][:, :, lo] + integral[:, lo][:, :, lo]
    box = (box / float(per_zone * pool + 1) ** 2).clamp(0.0, 1.0)  # [P, U, U], U = G + 2H: cell centred on zone u at u + H
    # the coarse grid layout (see local_views): rows q = u + p // 2 in [0, G + p - 1) stored at q + 1
    # between two outside rows; columns X = u + H in [0, mx p) stored at (X % p, X // p)
    q_len, mx = g + pool - 1, -(-(g + 2 * big_h) // pool)
    q_u = torch.arange(q_len) - pool // 2 + big_h  # index into box's u + H axis
    outside = torch.ones(len(walls), 1, box.shape[-1])
    rows_part = torch.cat([outside, box[:, q_u], outside], 1)  # [P, q_len + 2, U]
    cols = F.pad(rows_part, (0, mx * pool - box.shape[-1]), value=1.0)  # [P, q_len + 2, mx p]
    coarse_walls = cols.reshape(len(walls), q_len + 2, mx, pool).transpose(2, 3)  # [P, q_len + 2, p, mx]
    zones = torch.arange(g)
    near = lambda centre: ((zones[None, :] - centre[:, None]).abs() <= pool // 2).float()  # noqa: E731  [len, G]
    box_rows = near(torch.arange(q_len) - pool // 2)  # [q_len, G]
    m0, m1 = (big_h - pool // 2) // pool, (big_h + g - 1 + pool // 2) // pool  # blocks X // p that touch a zone
    x = torch.arange(pool)[:, None] + pool * torch.arange(m0, m1 + 1)[None, :]  # [p, W]: X of (phase, m0 + w)
    box_cols = near((x - big_h).reshape(-1)).T.contiguous()  # [G, p W]
    return ViewTables(
        float(config.area_m), zone, g, float(cell), s, sc, pool, int(config.num_uavs), n,
        fine_walls.to(torch.uint8).reshape(len(walls), -1), coarse_walls.contiguous(),
        box_rows, box_cols, m0, _pack_scales(pool, int(config.num_uavs)),
    )


def _runs(grid: torch.Tensor, starts: torch.Tensor, length: int, out: torch.Tensor) -> torch.Tensor:
    """Runs of ``length`` consecutive elements of a contiguous grid: starts [...] flat element
    indices -> out [..., length] (one index_select over the overlapping windows of the flat grid)."""
    table = grid.reshape(-1).as_strided((grid.numel() - length + 1, length), (1, 1))
    torch.index_select(table, 0, starts.reshape(-1), out=out.view(-1, length))
    return out


KEPT_OUTPUTS = 3  # per view and grids key: storages of earlier views, reused once nothing else holds them


def _output(kept: list, shape: tuple[int, ...], dtype: torch.dtype, dev: torch.device) -> torch.Tensor:
    """An uninitialised tensor of ``shape`` for local_views to fill. On the CPU it lies on the storage of an
    earlier view that nothing references any more (the allocator returns large blocks to the system, and a
    fresh block costs a page fault per 4 KB: 35 MB per call at B = 256), else on a new storage, kept in
    ``kept`` (the last KEPT_OUTPUTS); a view that a caller still holds, or that is shared, is never reused."""
    use_count = getattr(torch._C, "_storage_Use_Count", None)  # a private API: without it, fresh outputs
    if dev.type != "cpu" or use_count is None:
        return torch.empty(shape, dtype=dtype, device=dev)
    # the storage's reference count, 1 when only ``kept`` holds it (what torch._inductor's CUDA-graph trees read too)
    free = [s for s in kept if use_count(s._cdata) == 1 and not s.is_shared()]
    if free:
        storage = free[0]
    else:
        storage = torch.empty(shape, dtype=dtype).untyped_storage()
        kept.append(storage)
        del kept[:-KEPT_OUTPUTS]
    return torch.empty(0, dtype=dtype).set_(storage, 0, shape)


MAX_CACHED_GRIDS = 4  # per ViewTables: distinct (scenarios, dtype, device, thread) keys kept


def _cached(t: ViewTables, key: tuple, make):
    """t.grids[key], made by make() on first use; the oldest entry goes once MAX_CACHED_GRIDS are kept."""
    entry = t.grids.get(key)
    if entry is None:
        if len(t.grids) >= MAX_CACHED_GRIDS:
            t.grids.pop(next(iter(t.grids)))
        entry = t.grids[key] = make()
    return entry


def _kernel_state(t: ViewTables, nb: int, dtype: torch.dtype, dev: torch.device) -> tuple[tuple[list, list], torch.Tensor]:
    """What the kernel path keeps per (nb, dtype, device, thread): the storages of its earlier fine and
    coarse views (see _output), and the plans' padded wall rasters as float32 [P, N + 2h, N + 2h]."""
    side = t.fine_cells + 2 * (t.view_size // 2)
    return _cached(t, ("kernel", nb, dtype, str(dev), threading.get_ident()),
                   lambda: (([], []), t.fine_walls.reshape(-1, side, side).to(dtype).contiguous()))


def _grids(t: ViewTables, nb: int, dtype: torch.dtype, dev: torch.device) -> tuple[torch.Tensor, torch.Tensor, tuple[list, list]]:
    """The two grids local_views gathers from, made once per (nb, dtype, device, thread) and kept, and
    the storages of its earlier fine and coarse views (see _output).

    fine [P + 2 nb, N + 2h, N + 2h]: the P plans' padded wall rasters, then nb planes of other UAVs,
    then nb planes of zones not covered. coarse [P + 4 nb, G + p + 1, p, mx]: the P plans' coarse walls,
    then the 4 zone-mean channels, nb planes each. Every call writes the same parts of the scenario
    planes (and clears the UAV cells it set), so the rest stays as made: the walls and zeros are never
    copied or filled again.
    """
    def make():
        pool = t.fine_walls.shape[0]
        side = t.fine_cells + 2 * (t.view_size // 2)
        with torch.inference_mode(False):  # written in place by every later call, in inference mode or not
            fine_walls = t.fine_walls.reshape(pool, side, side).to(dtype)
            fine = torch.cat([fine_walls, fine_walls.new_zeros(2 * nb, *fine_walls.shape[1:])])
            coarse = torch.cat([t.coarse_walls.to(dtype), t.coarse_walls.new_zeros(4 * nb, *t.coarse_walls.shape[1:]).to(dtype)])
            return fine.to(dev), coarse.to(dev), ([], [])

    return _cached(t, (nb, dtype, str(dev), threading.get_ident()), make)


def local_views(
    tables: ViewTables,
    position_m: torch.Tensor,
    covered_count: torch.Tensor,
    steps: torch.Tensor,
    link_map: torch.Tensor,
    plan_index: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The fine and coarse views of every UAV from the compact scenario state.

    position_m [N, K, 2], covered_count [N, M] (F_m), steps [N] or [N, 1] (t), link_map [N, M],
    plan_index [N] long. Returns (view [N, K, 3, S, S], view_coarse [N, K, 5, Sc, Sc]) float32,
    channels FINE_CHANNELS and COARSE_CHANNELS; row 0 is the lowest y. Each channel is laid out once
    per scenario on a padded grid (the walls once per plan, see _grids); every row of every UAV's
    window is then a run of consecutive elements of it, and all of them are gathered with one
    index_select, on the CPU into the storage of an earlier call's views once nothing holds them
    (see _output). On the CPU, for float32 states, the C kernel of views_c computes the same values
    bit for bit in one pass, one scenario at a time (this tensor path is its fallback).
    """
    t = tables
    nb, k = position_m.shape[:2]
    g, s, sc, p, h = t.grid_size, t.view_size, t.coarse_size, t.pool, t.view_size // 2
    dev, dtype = position_m.device, covered_count.dtype
    pool = t.fine_walls.shape[0]
    if dev.type == "cpu" and nb and not 0 <= int(plan_index.min()) <= int(plan_index.max()) < pool:  # (no sync on GPUs)
        raise IndexError(f"plan_index must lie in [0, {pool}), the plans of these view tables; got "
                         f"{int(plan_index.min())} ... {int(plan_index.max())}")
    lib = views_c.library() if dev.type == "cpu" and dtype == torch.float32 else None
    if lib is not None:  # the CPU kernel (views_c): the same values, about half the time
        kept, walls = _kernel_state(t, nb, dtype, dev)
        view, coarse = _output(kept[0], (nb, k, 3, s, s), dtype, dev), _output(kept[1], (nb, k, 5, sc, sc), dtype, dev)
        views_c.fill_views(lib, t, walls, position_m, covered_count, steps, link_map, plan_index, view, coarse)
        return view, coarse
    n = t.fine_cells
    width = height = n + 2 * h
    fine, coarse_grid, kept = _grids(t, nb, dtype, dev)
    plan = plan_index.reshape(nb).long()
    # flat indices into the two grids: int32 (half the traffic of int64) where they stay below 2^31
    idx = torch.int32 if max(fine.numel(), coarse_grid.numel()) < 2**31 else torch.int64
    b = torch.arange(nb, dtype=idx, device=dev)[:, None]  # [N, 1]
    uncovered = covered_count == 0  # [N, M] bool

    # fine view [N, K, 3, S, S]: walls, other UAVs, zones not covered, every value 0 or 1
    cell = torch.round(position_m / t.cell_m).to(idx).clamp(0, n - 1)  # [N, K, 2] (x, y)
    plane = height * width
    r = (n - 1) // g  # fine cells per zone; fine cell f lies in zone min(f // r, G - 1)
    not_covered = fine[pool + nb :]
    wide = torch.stack([uncovered.view(torch.uint8)] * r, -1).view(nb, g, 1, g * r)  # columns r times
    inside = not_covered[:, h : h + r * g + 1, h : h + r * g + 1]  # the N x N cells of the hall
    inside[:, : r * g, : r * g].view(nb, g, r, g * r).copy_(wide.expand(nb, g, r, g * r))  # and rows r times
    inside[:, r * g, : r * g] = inside[:, r * g - 1, : r * g]  # the last cell row and column
    inside[:, :, r * g] = inside[:, :, r * g - 1]
    corner = (cell[..., 1] * width + cell[..., 0])[..., None, None]  # [N, K, 1, 1]: the window's first cell
    own = ((pool + b) * height + h) * width + h + corner[..., 0, 0]  # [N, K]: the UAV's cell, other-UAVs planes
    flat, own = fine.view(-1), own.reshape(-1).long()
    flat.index_add_(0, own, torch.ones(nb * k, dtype=dtype, device=dev))  # UAVs per cell ...
    crowded = flat.index_select(0, own).view(nb, k) > 1  # ... another UAV shares the UAV's own cell
    flat.index_fill_(0, own, 1.0)  # the channel is 0 / 1
    planes = torch.stack([plan.to(idx), pool + b[:, 0], pool + nb + b[:, 0]], -1)  # [N, 3]
    starts = (planes * plane)[:, None, :, None] + corner + torch.arange(s, dtype=idx, device=dev) * width  # [N, K, 3, S]
    view = _runs(fine, starts, s, _output(kept[0], (nb, k, 3, s, s), dtype, dev))  # [N, K, 3, S, S]
    flat.index_fill_(0, own, 0.0)  # clear the other-UAVs planes for the next call
    view[:, :, 1, h, h] = crowded.to(dtype)  # the UAV itself sits in the centre cell

    # coarse view: means of the zone channels over p x p zones on a grid whose column X = u + H (the
    # cell centred on zone column u) is stored at (X % p, X // p), so that a view row (Sc cells p zones
    # apart) is a run of it. The box sums are 0/1 matrix products on integer-valued channels (exact):
    # F_m, and the UAV counts, zones not covered and 2 x link map (packed into one channel, _pack_scales)
    zone = (position_m / t.zone_m).floor().to(idx).clamp(0, g - 1)  # [N, K, 2]
    q_len, big_h, mx = g + p - 1, (sc // 2) * p, t.coarse_walls.shape[-1]
    m0, blocks = t.box_first, t.box_cols.shape[1] // p
    means = coarse_grid[pool:].view(4, nb, q_len + 2, p, mx)[:, :, 1 : q_len + 1, :, m0 : m0 + blocks]
    # integer [C, N, M]: F_m, then s_c count + s_u not_covered + 2 link (packed) or the three one by one
    packed = t.pack_scales is not None
    s_c, s_u = t.pack_scales or (1.0, 1.0)
    integer = torch.empty(2 if packed else 4, nb, g * g, dtype=dtype, device=dev)
    integer[0] = covered_count
    if packed:
        torch.add(2.0 * link_map, uncovered.to(dtype), alpha=s_u, out=integer[1])
    else:
        integer[1].zero_()
        integer[2] = uncovered
        torch.mul(link_map, 2.0, out=integer[3])
    uavs = ((b + nb) * g * g + zone[..., 1] * g + zone[..., 0]).reshape(-1).long()  # each UAV's zone in integer[1]
    integer.view(-1).index_add_(0, uavs, torch.full((nb * k,), s_c, dtype=dtype, device=dev))
    box = torch.matmul(torch.matmul(t.box_rows, integer.view(-1, nb, g, g)).view(-1, g), t.box_cols)  # [C N q_len, p W]
    box = box.view(-1, nb, q_len, p, blocks)
    if packed:  # exact: the scales are powers of 2 above the lower terms' sums
        count = torch.floor(box[1] / s_c)
        not_covered = torch.floor(box[1].sub_(count, alpha=s_c) / s_u)
        link = box[1].sub_(not_covered, alpha=s_u)
    else:
        count, not_covered, link = box[1:]
    # means: count / (K - 1), F_m / (p^2 t), zones / p^2, 2 link / (2 p^2)
    torch.div(count, float(max(t.num_uavs - 1, 1)), out=means[0])
    divisor = torch.tensor([p * p, p * p, 2 * p * p], dtype=dtype, device=dev)[:, None].repeat(1, nb)
    divisor[0] *= steps.reshape(nb).clamp_min(1.0)
    for channel, value in enumerate((box[0], not_covered, link)):
        torch.div(value, divisor[channel, :, None, None, None], out=means[1 + channel])
    row_stride, plane = p * mx, (q_len + 2) * p * mx
    q_rows = zone[..., 1:2] + torch.arange(sc, dtype=idx, device=dev) * p - big_h + p // 2  # [N, K, Sc]
    q_rows = q_rows.clamp(-1, q_len) + 1  # outside the grid: one of the two outside rows
    column = (zone[..., 0] % p) * mx + zone[..., 0] // p  # [N, K]: where the UAV's first view column is stored
    planes = torch.cat([plan.to(idx)[:, None], pool + b + nb * torch.arange(4, dtype=idx, device=dev)], -1)  # [N, 5]
    starts = (planes * plane)[:, None, :, None] + (q_rows * row_stride + column[..., None])[:, :, None, :]  # [N, K, 5, Sc]
    coarse = _runs(coarse_grid, starts, sc, _output(kept[1], (nb, k, 5, sc, sc), dtype, dev))  # [N, K, 5, Sc, Sc]
    centre = coarse[:, :, 1, sc // 2, sc // 2]
    coarse[:, :, 1, sc // 2, sc // 2] = (centre - 1.0 / max(t.num_uavs - 1, 1)).clamp(0.0, 1.0)  # the UAV itself
    return view, coarse


def update_link_map(link_map: torch.Tensor, position_m: torch.Tensor, link_ok: torch.Tensor, zone_m: float, grid_size: int) -> torch.Tensor:
    """link_map [B, M] after a slot: the zones holding a UAV get 1 if a UAV there has a link, else 0.5."""
    zone = (position_m / zone_m).floor().long().clamp(0, grid_size - 1)
    index = zone[..., 1] * grid_size + zone[..., 0]  # [B, K]
    return link_map.scatter(1, index, 0.0).scatter_reduce_(1, index, 0.5 + 0.5 * link_ok.to(link_map.dtype), "amax")


def scale_sinr(sinr_db: torch.Tensor) -> torch.Tensor:
    """The per-UAV SINR scalar of the local observation: clamp to [-20, 30] dB, map to [0, 1]."""
    return (sinr_db.clamp(SINR_LOW_DB, SINR_HIGH_DB) - SINR_LOW_DB) / (SINR_HIGH_DB - SINR_LOW_DB)


class RebuildViews(Transform):
    """Replay-buffer transform: drops the views on write, rebuilds them on sample.

    ``TensorDictReplayBuffer(storage=..., transform=RebuildViews(env))``: ``inv`` (called by
    ``extend``) removes ``("agents", "view")``, ``("agents", "view_coarse")`` and their ``"next"``
    copies; ``forward`` (called by ``sample``) rebuilds them for the root and for ``"next"`` from
    STATE_KEYS, for data of any batch shape [..., K].
    """

    def __init__(self, env_or_tables) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.tables = env_or_tables if isinstance(env_or_tables, ViewTables) else env_or_tables.view_tables

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        return tensordict.exclude(*VIEW_KEYS, *(("next", *key) for key in VIEW_KEYS))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        for prefix in ((), ("next",)):
            if (*prefix, "covered_count") not in tensordict.keys(True):
                continue
            sub = tensordict.get(prefix) if prefix else tensordict
            lead = sub.batch_size
            flat = sub.reshape(-1)
            tables = self.tables if self.tables.fine_walls.device == flat.device else self.tables.to(flat.device)
            view, coarse = local_views(
                tables, flat.get(("agents", "position_m")), flat.get("covered_count"), flat.get("steps"),
                flat.get("link_map"), flat.get("plan_index"),
            )
            k = view.shape[1]
            tensordict.set((*prefix, "agents", "view"), view.reshape(*lead, k, *view.shape[2:]))
            tensordict.set((*prefix, "agents", "view_coarse"), coarse.reshape(*lead, k, *coarse.shape[2:]))
        return tensordict

"""Procedural halls: rooms, corridors and doorways on the zone grid (issue 11, design section 7).

``generate_floorplan(seed, area_m, grid_size)`` is a pure function of its arguments. It divides the
hall recursively (Python's ``random.Random(seed)``, so a seed gives the same plan everywhere):
each region is either kept as a room or split by a wall along a zone border, and with some
probability the split is a corridor (two parallel walls 2-3 zones apart, the strip between them
never divided further). Every split wall gets one or more doorways 1-3 zones wide, so the two
halves of every split stay joined and the whole hall is connected; a later wall never ends inside
an earlier doorway. Leaf rooms may get a stub (a partial wall from one side, leaving at least one
zone open). Each plan draws its own style (smallest room, how eagerly rooms split, how often a
split is a corridor, how many extra doors, how many stubs), so plans vary in room count, sizes,
door widths and corridor layout.

Wall edges within ``START_CLEARANCE_M`` of either base-station corner are removed, and the plan is
checked (``check_generated``): at least 3 walls, every zone reachable from both take-off corners
under the env's motion rule at zone resolution (two 4-adjacent zones connect iff the segment
between their centres touches no wall). A failed check draws again from the same stream.

    python -m uav_torchrl.world.generate --n 12 --out plans.png   # draw 12 plans
    python -m uav_torchrl.world.generate --n 12 --yaml DIR          # write DIR/generated_<seed>.yaml
"""

from __future__ import annotations

import argparse
import functools
import math
import random
from dataclasses import dataclass
from pathlib import Path

import torch
import yaml

from uav_torchrl.world.coverage import CoverageTable, _coverage_table, stack_coverage_tables
from uav_torchrl.world.floorplan import START_CLEARANCE_M, Floorplan
from uav_torchrl.world.motion import point_segment_distance_m
from uav_torchrl.world.geodesic import reachable_zones

GENERATED = "generated"  # the UAVEnvConfig.floorplan value that selects procedural halls
MIN_GRID_SIZE = 8
MIN_WALLS = 3
MAX_ATTEMPTS = 64


# ------------------------------------------------------------------ zone-grid edges
class _Edges:
    """Wall edges on zone borders. v[i][j]: wall on x = i between y = j and j + 1 (zone units);
    h[j][i]: wall on y = j between x = i and i + 1. Lines 0 and G are the hall boundary (solid,
    never emitted as walls)."""

    def __init__(self, g: int) -> None:
        self.g = g
        self.v = [[False] * g for _ in range(g + 1)]
        self.h = [[False] * g for _ in range(g + 1)]

    def solid_h(self, j: int, i: int) -> bool:
        return j in (0, self.g) or self.h[j][i]

    def solid_v(self, i: int, j: int) -> bool:
        return i in (0, self.g) or self.v[i][j]

    def vertical_end_ok(self, x: int, y: int) -> bool:
        """A vertical wall at x may end on the horizontal line y unless it would land inside a doorway."""
        return x in (0, self.g) or self.solid_h(y, x - 1) or self.solid_h(y, x)

    def horizontal_end_ok(self, y: int, x: int) -> bool:
        return y in (0, self.g) or self.solid_v(x, y - 1) or self.solid_v(x, y)

    def segments(self, zone_m: float) -> list[list[float]]:
        """Maximal straight runs of wall edges as [x0, y0, x1, y1] in metres."""
        out = []
        for vertical, lines in ((True, self.v), (False, self.h)):
            for k in range(1, self.g):
                run = None
                for t in range(self.g + 1):
                    on = t < self.g and lines[k][t]
                    if on and run is None:
                        run = t
                    elif not on and run is not None:
                        a, b = run * zone_m, t * zone_m
                        out.append([k * zone_m, a, k * zone_m, b] if vertical else [a, k * zone_m, b, k * zone_m])
                        run = None
        return out


def _draw_style(rng: random.Random, g: int) -> dict:
    """Per-plan style: the knobs that make plans differ in room count, size and corridor layout."""
    min_room = rng.randint(max(2, g // 10), max(3, g // 5))
    return {
        "min_room": min_room,  # zones: no room or corridor side narrower than this
        "max_room": rng.randint(max(2 * min_room, g // 4), max(2 * min_room + 1, g // 2)),  # wider rooms always split
        "split_p": rng.uniform(0.25, 0.8),  # chance a splittable region no wider than max_room splits
        "corridor_p": rng.choice([0.0, 0.15, 0.35, 0.6]),
        "extra_door_p": rng.uniform(0.0, 0.7),
        "stub_p": rng.uniform(0.0, 0.5),
    }


def _doorways(rng: random.Random, lo: int, hi: int, extra_door_p: float) -> list[tuple[int, int]]:
    """Doorways [start, end) (zone units) on a wall running from lo to hi: at least one, 1-3 zones wide."""
    length = hi - lo
    count = 1
    while count < 3 and length >= 6 * (count + 1) and rng.random() < extra_door_p:
        count += 1
    doors = []
    for _ in range(count):
        width = rng.randint(1, max(1, min(3, length - 1)))
        start = rng.randint(lo, hi - width)
        doors.append((start, start + width))
    return doors


def _build_wall(edges: _Edges, vertical: bool, at: int, lo: int, hi: int, doors) -> None:
    lines = edges.v if vertical else edges.h
    for t in range(lo, hi):
        lines[at][t] = not any(a <= t < b for a, b in doors)


def _split_positions(edges: _Edges, vertical: bool, lo: int, hi: int, a: int, b: int, margin: int) -> list[int]:
    """Lines in [lo + margin, hi - margin] where a wall from a to b would not end inside a doorway."""
    ok = edges.vertical_end_ok if vertical else edges.horizontal_end_ok
    return [s for s in range(lo + margin, hi - margin + 1) if ok(s, a) and ok(s, b)]


def _divide(edges: _Edges, rng: random.Random, style: dict, region: tuple[int, int, int, int], depth: int = 0) -> None:
    """Recursive division of the region (c0, r0, c1, r1) in zone units."""
    c0, r0, c1, r1 = region
    width, height = c1 - c0, r1 - r0
    m = style["min_room"]
    big = max(width, height) > style["max_room"]
    if max(width, height) < 2 * m or (not big and rng.random() > style["split_p"]) or depth > 12:
        _maybe_stub(edges, rng, style, region)
        return
    orders = [True, False] if width > height or (width == height and rng.random() < 0.5) else [False, True]
    for vertical in orders:
        lo, hi, a, b = (c0, c1, r0, r1) if vertical else (r0, r1, c0, c1)
        if hi - lo < 2 * m:
            continue
        corridor_w = rng.randint(2, 3)
        if hi - lo >= 2 * m + corridor_w and rng.random() < style["corridor_p"]:
            first = _split_positions(edges, vertical, lo, hi - corridor_w, a, b, m)
            pairs = [s for s in first if s + corridor_w in _split_positions(edges, vertical, lo + corridor_w, hi, a, b, m)]
            if pairs:
                s = rng.choice(pairs)
                for at in (s, s + corridor_w):
                    _build_wall(edges, vertical, at, a, b, _doorways(rng, a, b, style["extra_door_p"]))
                left = (c0, r0, s, r1) if vertical else (c0, r0, c1, s)
                right = (s + corridor_w, r0, c1, r1) if vertical else (c0, s + corridor_w, c1, r1)
                _divide(edges, rng, style, left, depth + 1)
                _divide(edges, rng, style, right, depth + 1)
                return
        options = _split_positions(edges, vertical, lo, hi, a, b, m)
        if not options:
            continue
        s = rng.choice(options)
        _build_wall(edges, vertical, s, a, b, _doorways(rng, a, b, style["extra_door_p"]))
        left = (c0, r0, s, r1) if vertical else (c0, r0, c1, s)
        right = (s, r0, c1, r1) if vertical else (c0, s, c1, r1)
        _divide(edges, rng, style, left, depth + 1)
        _divide(edges, rng, style, right, depth + 1)
        return
    _maybe_stub(edges, rng, style, region)


def _maybe_stub(edges: _Edges, rng: random.Random, style: dict, region: tuple[int, int, int, int]) -> None:
    """A partial wall from one side of a leaf room into it, its free end at least one zone from the far side."""
    c0, r0, c1, r1 = region
    if rng.random() >= style["stub_p"]:
        return
    vertical = rng.random() < 0.5
    lo, hi, a, b = (c0, c1, r0, r1) if vertical else (r0, r1, c0, c1)
    if hi - lo < 3 or b - a < 3:
        return
    from_low = rng.random() < 0.5
    ok = edges.vertical_end_ok if vertical else edges.horizontal_end_ok
    options = [s for s in range(lo + 1, hi) if ok(s, a if from_low else b)]
    if not options:
        return
    s = rng.choice(options)
    length = rng.randint(1, b - a - 2)
    span = (a, a + length) if from_low else (b - length, b)
    lines = edges.v if vertical else edges.h
    for t in range(*span):
        lines[s][t] = True


def _clear_corners(edges: _Edges, zone_m: float, area_m: float) -> None:
    """Remove every wall edge within START_CLEARANCE_M of a base-station corner."""
    corners = torch.tensor([[0.0, 0.0], [area_m, area_m]])
    g = edges.g
    for vertical, lines in ((True, edges.v), (False, edges.h)):
        for k in range(1, g):
            for t in range(g):
                if not lines[k][t]:
                    continue
                seg = [k, t, k, t + 1] if vertical else [t, k, t + 1, k]
                wall = torch.tensor([seg], dtype=torch.float32) * zone_m
                if bool((point_segment_distance_m(corners, wall) < START_CLEARANCE_M).any()):
                    lines[k][t] = False


# ------------------------------------------------------------------ checks
def check_generated(walls_m: torch.Tensor, area_m: float, grid_size: int) -> str | None:
    """None if the plan is acceptable, else the reason (too few walls, a corner too close, a zone cut off)."""
    if walls_m.shape[0] < MIN_WALLS:
        return f"{walls_m.shape[0]} walls (at least {MIN_WALLS} required)"
    corners = torch.tensor([[0.0, 0.0], [area_m, area_m]])
    if bool((point_segment_distance_m(corners, walls_m) < START_CLEARANCE_M).any()):
        return f"a wall within {START_CLEARANCE_M} m of a base-station corner"
    m = grid_size**2
    for start in (0, m - 1):
        reached = reachable_zones(walls_m, area_m, grid_size, start)
        if not bool(reached.all()):
            return f"{int((~reached).sum())} zones unreachable from zone {start}"
    return None


# ------------------------------------------------------------------ generator
def generate_floorplan(seed: int, area_m: float = 500.0, grid_size: int = 32) -> Floorplan:
    """A procedural hall for ``seed`` (any int): walls_m [W, 4] in metres on zone borders, W >= 3."""
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise ValueError(f"seed={seed!r}: must be an integer")
    if not isinstance(grid_size, int) or isinstance(grid_size, bool) or grid_size < MIN_GRID_SIZE:
        raise ValueError(f"grid_size={grid_size!r}: generated floor plans need an integer grid_size >= {MIN_GRID_SIZE}")
    if not (isinstance(area_m, (int, float)) and math.isfinite(area_m) and area_m > 0):
        raise ValueError(f"area_m={area_m!r}: must be a positive number of metres")
    zone_m = area_m / grid_size
    rng = random.Random(seed)
    reason = None
    for _ in range(MAX_ATTEMPTS):
        edges = _Edges(grid_size)
        _divide(edges, rng, _draw_style(rng, grid_size), (0, 0, grid_size, grid_size))
        _clear_corners(edges, zone_m, float(area_m))
        walls_m = torch.tensor(edges.segments(zone_m), dtype=torch.float32).reshape(-1, 4)
        reason = check_generated(walls_m, float(area_m), grid_size)
        if reason is None:
            return Floorplan(name=f"{GENERATED}_{seed}", area_m=float(area_m), walls_m=walls_m)
    raise ValueError(
        f"seed={seed}, area_m={area_m}, grid_size={grid_size}: no acceptable plan in {MAX_ATTEMPTS} draws (last: {reason})"
    )


def generate_floorplans(seeds, area_m: float = 500.0, grid_size: int = 32, progress: bool = False) -> list[Floorplan]:
    """One plan per seed (an iterable of ints), with a tqdm bar when ``progress``."""
    seeds = list(seeds)
    if progress:
        from tqdm import tqdm

        seeds = tqdm(seeds, desc="generating floor plans", unit="plan")
    return [generate_floorplan(int(s), area_m, grid_size) for s in seeds]


def pad_walls(walls: list[torch.Tensor]) -> torch.Tensor:
    """Stack per-plan walls [W_i, 4] into [P, max W_i, 4], padding with NaN rows (which never block)."""
    width = max([w.shape[0] for w in walls] + [1])
    out = torch.full((len(walls), width, 4), float("nan"))
    for i, w in enumerate(walls):
        out[i, : w.shape[0]] = w
    return out


@dataclass(frozen=True)
class PlanPool:
    """P pre-generated plans for floorplan="generated": seeds [P]; walls_m [P, W, 4] NaN-padded;
    wall_map [P, G, G] (the ``map`` observation's wall channel); coverage, a stacked CoverageTable."""

    seeds: tuple[int, ...]
    walls_m: torch.Tensor
    wall_map: torch.Tensor
    coverage: CoverageTable

    @property
    def size(self) -> int:
        return len(self.seeds)

    def plan(self, index: int) -> Floorplan:
        """Plan ``index`` as a Floorplan (its NaN rows dropped)."""
        walls = self.walls_m[index]
        return Floorplan(f"{GENERATED}_{self.seeds[index]}", self.coverage.zone_m * self.coverage.grid_size,
                         walls[~torch.isnan(walls).any(-1)].cpu())

    def to(self, device: torch.device | str) -> "PlanPool":
        return PlanPool(self.seeds, self.walls_m.to(device), self.wall_map.to(device), self.coverage.to(device))


def pool_seeds(seed: int, size: int) -> tuple[int, ...]:
    """The plan seeds of a pool: ``size`` draws from a generator seeded with ``seed``."""
    gen = torch.Generator().manual_seed(int(seed) % 2**63)
    return tuple(int(s) for s in torch.randint(0, 2**62, (size,), generator=gen))


@functools.lru_cache(maxsize=4)
def plan_pool(seed: int, size: int, area_m: float, grid_size: int, coverage_range_m: float) -> PlanPool:
    """``size`` generated plans (seeds from ``pool_seeds(seed, size)``) with their coverage tables (cached)."""
    seeds = pool_seeds(seed, size)
    items = seeds
    if size >= 16:
        from tqdm import tqdm

        items = tqdm(seeds, desc="generating floor plans", unit="plan", leave=False)
    plans = [generate_floorplan(s, area_m, grid_size) for s in items]
    return make_plan_pool(plans, grid_size, coverage_range_m, seeds)


def make_plan_pool(
    plans: list[Floorplan], grid_size: int, coverage_range_m: float, seeds: tuple[int, ...] | None = None
) -> PlanPool:
    """A pool of any plans of one hall size (generated, loaded from YAML, or drawn by hand), with
    their coverage tables and wall maps; ``UAVNavigationEnv.set_plan_pool`` puts it in an env."""
    from uav_torchrl.world import rasterise_walls  # the map raster lives with the env's wall geometry

    if not plans:
        raise ValueError("make_plan_pool: plans is empty; give at least one Floorplan")
    area_m = plans[0].area_m
    if any(p.area_m != area_m for p in plans):
        raise ValueError(f"make_plan_pool: every plan must have area_m={area_m}; got {[p.area_m for p in plans]}")
    tables = [  # bypass coverage_table's 32-entry cache: a pool would flush the fixed plans from it
        _coverage_table.__wrapped__(tuple(map(tuple, p.walls_m.tolist())), float(area_m), grid_size, float(coverage_range_m))
        for p in plans
    ]
    wall_map = torch.stack([rasterise_walls(p.walls_m, area_m, grid_size) for p in plans])
    seeds = tuple(range(len(plans))) if seeds is None else tuple(seeds)
    return PlanPool(seeds, pad_walls([p.walls_m for p in plans]), wall_map, stack_coverage_tables(tables))


def write_floorplan_yaml(plan: Floorplan, path: str | Path) -> Path:
    """Write a plan in the YAML format ``load_floorplan`` reads (area_m, walls in metres)."""
    path = Path(path)
    body = {"name": plan.name, "area_m": plan.area_m, "walls": [[float(v) for v in w] for w in plan.walls_m.tolist()]}
    header = f"# {plan.name}: a procedural hall (uav_torchrl.world.generate); walls [x0, y0, x1, y1] in metres\n"
    path.write_text(header + yaml.safe_dump(body, default_flow_style=None, sort_keys=False))
    return path


def plot_floorplans(plans: list[Floorplan], path: str | Path, grid_size: int | None = None) -> Path:
    """A grid of panels, one per plan: walls in black, base-station corners as red triangles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(plans)
    cols = min(4, max(1, n))
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.3 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, plan in zip(axes.ravel(), plans):
        a = plan.area_m
        if grid_size:
            for t in range(grid_size + 1):
                ax.axhline(t * a / grid_size, color="0.92", lw=0.4)
                ax.axvline(t * a / grid_size, color="0.92", lw=0.4)
        ax.plot([0, a, a, 0, 0], [0, 0, a, a, 0], color="k", lw=1.5)
        for x0, y0, x1, y1 in plan.walls_m.tolist():
            ax.plot([x0, x1], [y0, y1], color="k", lw=1.5)
        ax.plot([0, a], [0, a], "r^", ms=7, clip_on=False)
        ax.set_title(f"{plan.name} ({plan.walls_m.shape[0]} walls)", fontsize=8)
        ax.set_xlim(0, a)
        ax.set_ylim(0, a)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m uav_torchrl.world.generate", description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=12, help="number of plans (default 12)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first plan; plan i uses seed + i")
    parser.add_argument("--area-m", type=float, default=500.0, help="hall side in metres (default 500)")
    parser.add_argument("--grid-size", type=int, default=32, help="zones per side (default 32)")
    parser.add_argument("--out", type=str, default=None, help="PNG file to draw the plans into")
    parser.add_argument("--yaml", type=str, default=None, help="folder to write generated_<seed>.yaml files into")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error(f"--n={args.n}: must be >= 1")
    if args.out is None and args.yaml is None:
        args.out = "plans.png"
    try:
        plans = generate_floorplans(range(args.seed, args.seed + args.n), args.area_m, args.grid_size, progress=True)
    except ValueError as exc:
        parser.error(str(exc))
    if args.out:
        print(f"wrote {plot_floorplans(plans, args.out, args.grid_size)}")
    if args.yaml:
        folder = Path(args.yaml)
        folder.mkdir(parents=True, exist_ok=True)
        for plan in plans:
            write_floorplan_yaml(plan, folder / f"{plan.name}.yaml")
        print(f"wrote {len(plans)} floor plans to {folder}/ (use floorplan={folder}/{plans[0].name}.yaml)")
    for plan in plans:
        print(f"{plan.name}: {plan.walls_m.shape[0]} walls")


if __name__ == "__main__":
    main()

"""Floor plans: wall segments read from YAML, validated and scaled (rasters: ``world.raster``)."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

import torch
import yaml

from uav_torchrl.world.geodesic import reachable_zones
from uav_torchrl.world.motion import point_segment_distance_m

FLOORPLAN_DIR = Path(__file__).parent / "floorplans"
START_CLEARANCE_M = 10.0  # no wall may come this close to a base-station corner (UAVs start there)


@dataclass(frozen=True)
class Floorplan:
    """Walls as segments ``walls_m`` [W, 4] = (x0, y0, x1, y1) in metres, for a hall of side ``area_m``."""

    name: str
    area_m: float
    walls_m: torch.Tensor


def available_floorplans() -> list[str]:
    return sorted(p.stem for p in FLOORPLAN_DIR.glob("*.yaml"))


def _resolve(name_or_path: str) -> Path:
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml"):
        if not path.is_file():
            raise ValueError(f"floorplan={name_or_path!r}: file not found")
        return path
    path = FLOORPLAN_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        raise ValueError(
            f"floorplan={name_or_path!r}: unknown floor plan; allowed: {available_floorplans()}, 'generated' "
            "(procedural halls, in the env) or a path to a .yaml file"
        )
    return path


def load_floorplan(name_or_path: str, area_m: float, grid_size: int = 32) -> Floorplan:
    """Load a built-in floor plan by name or a YAML file by path, scaled to a hall of side area_m.

    The file holds ``area_m`` (the side its coordinates refer to) and ``walls``, a list of
    [x0, y0, x1, y1] in metres. Raises ValueError naming the field for any malformed content. A
    file with a room that no UAV can reach on the ``grid_size`` zone grid (``unreachable_rooms``)
    is loaded with one line ``warning: ...`` on stderr naming the room's zones (once per process).
    """
    path = _resolve(name_or_path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"floorplan file {path}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"floorplan file {path}: expected a mapping with 'area_m' and 'walls', got {type(data).__name__}")
    file_area = data.get("area_m")
    if not isinstance(file_area, (int, float)) or isinstance(file_area, bool) or not file_area > 0:
        raise ValueError(f"floorplan file {path}: area_m={file_area!r}, must be a positive number of metres")
    walls = data.get("walls")
    if not isinstance(walls, list):
        raise ValueError(f"floorplan file {path}: walls={walls!r}, must be a list of [x0, y0, x1, y1]")
    for i, wall in enumerate(walls):
        if (
            not isinstance(wall, (list, tuple))
            or len(wall) != 4
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in wall)
        ):
            raise ValueError(f"floorplan file {path}: walls[{i}]={wall!r}, must be 4 finite numbers [x0, y0, x1, y1]")
        if not all(0 <= v <= file_area for v in wall):
            raise ValueError(f"floorplan file {path}: walls[{i}]={wall!r} lies outside [0, area_m={file_area}]")
        if wall[0] == wall[2] and wall[1] == wall[3]:
            raise ValueError(f"floorplan file {path}: walls[{i}]={wall!r} has zero length")
    walls_m = torch.tensor(walls, dtype=torch.float32).reshape(-1, 4) * (area_m / file_area)
    for corner in ((0.0, 0.0), (area_m, area_m)):
        if len(walls_m) and bool((point_segment_distance_m(torch.tensor(corner), walls_m) < START_CLEARANCE_M).any()):
            raise ValueError(
                f"floorplan file {path}: a wall passes within {START_CLEARANCE_M} m of the base-station corner {corner}"
            )
    if path.parent != FLOORPLAN_DIR:  # the built-in plans are checked by the tests
        warn_unreachable(path, walls_m, float(area_m), grid_size)
    return Floorplan(name=str(data.get("name", path.stem)), area_m=float(area_m), walls_m=walls_m)


def unreachable_rooms(walls_m: torch.Tensor, area_m: float, grid_size: int) -> list[list[int]]:
    """The rooms no UAV can reach: groups of zones (index row * G + column, ascending) joined to each
    other but to neither base-station corner's zone (0 and G * G - 1) by zone-to-zone moves
    (``geodesic.reachable_zones``: 4-adjacent zones whose centres' segment touches no wall). [] when
    every zone can be reached."""

    left = ~(reachable_zones(walls_m, area_m, grid_size, 0) | reachable_zones(walls_m, area_m, grid_size, grid_size**2 - 1))
    rooms = []
    while bool(left.any()):
        room = left & reachable_zones(walls_m, area_m, grid_size, int(left.nonzero()[0, 0]))
        rooms.append(room.nonzero()[:, 0].tolist())
        left &= ~room
    return rooms


def room_text(zones: list[int], grid_size: int) -> str:
    """``"4 zones in rows 2-3, columns 5-6 (zones 69, 70, 101, 102)"``: where a room of zone indices lies."""
    rows, cols = [z // grid_size for z in zones], [z % grid_size for z in zones]
    listed = ", ".join(str(z) for z in zones[:6]) + (", ..." if len(zones) > 6 else "")
    return (f"{len(zones)} zone{'s' if len(zones) > 1 else ''} in rows {min(rows)}-{max(rows)}, "
            f"columns {min(cols)}-{max(cols)} (zone{'s' if len(zones) > 1 else ''} {listed})")


_ROOMS: dict[tuple, list[list[int]]] = {}  # (path, area, grid, walls) -> unreachable_rooms, warned once


def warn_unreachable(path: Path, walls_m: torch.Tensor, area_m: float, grid_size: int) -> list[list[int]]:
    """One line ``warning: ...`` on stderr (once per plan and grid in a process) when the plan has
    rooms no UAV can reach; returns them (``unreachable_rooms``)."""
    key = (str(path), area_m, grid_size, tuple(walls_m.flatten().tolist()))
    if key in _ROOMS:
        return _ROOMS[key]
    rooms = _ROOMS[key] = unreachable_rooms(walls_m, area_m, grid_size)
    if rooms:
        print(f"warning: floorplan file {path}: {len(rooms)} room{'s' if len(rooms) > 1 else ''} no UAV can reach "
              f"from the base-station corners (on the {grid_size} x {grid_size} zone grid): "
              + "; ".join(room_text(r, grid_size) for r in rooms[:4]) + ("; ..." if len(rooms) > 4 else "")
              + " (its zones count in the coverage score of every policy)", file=sys.stderr, flush=True)
    return rooms

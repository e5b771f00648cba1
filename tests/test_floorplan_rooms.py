"""A floor plan with a room no UAV can reach is loaded with one warning line naming the room's zones."""

from __future__ import annotations

import pytest
import torch

from uav_torchrl.world import available_floorplans, load_floorplan
from uav_torchrl.world.floorplan import room_text, unreachable_rooms

# a closed square box with walls at 200 m and 300 m: zone side 500 / 32 = 15.625 m, so the zone centres
# (c + 0.5) * 15.625 inside it are those of columns (and rows) 13..18 (210.9 m .. 289.1 m): 6 x 6 = 36 zones
BOX = "area_m: 500\nwalls:\n  - [200, 200, 300, 200]\n  - [300, 200, 300, 300]\n  - [300, 300, 200, 300]\n  - [200, 300, 200, 200]\n"
DOOR = BOX.replace("  - [200, 200, 300, 200]\n", "  - [200, 200, 240, 200]\n  - [260, 200, 300, 200]\n")  # a 20 m doorway


def test_a_closed_room_is_found_zone_by_zone(write_floorplan):
    walls = load_floorplan(write_floorplan(BOX), 500.0).walls_m
    (room,) = unreachable_rooms(walls, 500.0, 32)
    assert room == [r * 32 + c for r in range(13, 19) for c in range(13, 19)]
    assert room_text(room, 32).startswith("36 zones in rows 13-18, columns 13-18 (zones 429, 430,")


def test_two_closed_rooms_are_two_rooms(write_floorplan):
    # a second box round the zones of rows and columns 2..3 (centres 39.1 m and 54.7 m)
    second = "  - [30, 30, 62, 30]\n  - [62, 30, 62, 62]\n  - [62, 62, 30, 62]\n  - [30, 62, 30, 30]\n"
    walls = load_floorplan(write_floorplan(BOX + second), 500.0).walls_m
    rooms = unreachable_rooms(walls, 500.0, 32)
    assert [len(r) for r in rooms] == [4, 36] and rooms[0] == [66, 67, 98, 99]


def test_the_warning_is_one_line_once(write_floorplan, capsys):
    path = write_floorplan(BOX, "closed_box")
    load_floorplan(path, 500.0)
    load_floorplan(path, 500.0)  # the env, the baselines and the checks all load it: one line
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1, err
    assert err[0].startswith(f"warning: floorplan file {path}: 1 room no UAV can reach")
    assert "36 zones in rows 13-18, columns 13-18" in err[0]


def test_a_room_with_a_doorway_is_not_reported(write_floorplan, capsys):
    walls = load_floorplan(write_floorplan(DOOR), 500.0).walls_m
    assert unreachable_rooms(walls, 500.0, 32) == []
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("name", available_floorplans())
def test_every_built_in_plan_is_reachable(name):
    assert unreachable_rooms(load_floorplan(name, 500.0).walls_m, 500.0, 32) == []


def test_the_open_hall_has_no_room():
    assert unreachable_rooms(torch.zeros(0, 4), 500.0, 8) == []

"""World against hand-built layouts: floor plans, segment tests, motion, coverage (docs/design.md).

Motion is checked against an independent float64 geometry (parametric intersection and
segment distances written here), coverage against zone sets worked out by hand.
"""

from __future__ import annotations

import math
from collections import deque
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import MALFORMED_PLANS
from hypothesis import given, settings
from hypothesis import strategies as st

from uav_torchrl.world import (
    action_directions,
    available_floorplans,
    continuous_displacement_m,
    coverage_table,
    covered_zones,
    covering_mask,
    crosses_walls,
    jain_fairness,
    load_floorplan,
    move_by,
    move_uavs,
    segments_intersect,
    zone_centres_m,
    zone_of,
)

PROPERTY = settings(max_examples=25, deadline=None, derandomize=True)
NO_WALLS = torch.zeros(0, 4)
S = 1.0 / math.sqrt(2.0)
# action -> unit direction, from the documented action table (HELPERS.md / motion.ACTION_NAMES_9)
HAND_DIRECTIONS = {
    0: (0, 0), 1: (0, 1), 2: (1, 0), 3: (0, -1), 4: (-1, 0), 5: (S, S), 6: (S, -S), 7: (-S, -S), 8: (-S, S)
}


# ------------------------------------------------------------------- floor plans
def test_builtin_floorplans_load():
    assert {"open", "paper_hall", "maze"} <= set(available_floorplans())
    open_ = load_floorplan("open", 500.0)
    assert open_.walls_m.shape == (0, 4) and open_.area_m == 500.0
    hall = load_floorplan("paper_hall", 500.0)
    assert hall.walls_m.shape == (10, 4)
    assert hall.walls_m[0].tolist() == [250.0, 0.0, 250.0, 109.375]
    maze = load_floorplan("maze", 500.0)
    assert maze.walls_m.shape == (10, 4)
    for plan in (hall, maze):
        assert plan.walls_m.min() >= 0 and plan.walls_m.max() <= 500
        # every built-in wall runs along zone borders (multiples of 500 / 32 m)
        np.testing.assert_allclose(np.remainder(plan.walls_m.numpy() / 15.625 + 0.5, 1.0), 0.5, atol=1e-6)
    # coordinates are rescaled to the hall's side
    assert load_floorplan("paper_hall", 1000.0).walls_m[0].tolist() == [500.0, 0.0, 500.0, 218.75]


@pytest.mark.parametrize("name", ["open", "paper_hall", "maze"])
def test_every_zone_is_reachable_from_the_base_station_corners(name):
    """A UAV can fly (zone centre to zone centre, without touching a wall) from (0, 0) everywhere."""
    g = 32
    walls = load_floorplan(name, 500.0).walls_m
    centres = zone_centres_m(500.0, g)
    seen, todo = {0}, deque([0])
    while todo:
        m = todo.popleft()
        row, col = divmod(m, g)
        for dc, dr in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            c, r = col + dc, row + dr
            n = r * g + c
            if 0 <= c < g and 0 <= r < g and n not in seen and not crosses_walls(centres[m], centres[n], walls):
                seen.add(n)
                todo.append(n)
    assert len(seen) == g * g


def test_malformed_floorplan_files_raise_value_error_naming_the_field(write_floorplan):
    for what, (content, needle) in MALFORMED_PLANS.items():
        path = write_floorplan(content)
        with pytest.raises(ValueError) as info:
            load_floorplan(path, 100.0)
        assert needle in str(info.value), what
    with pytest.raises(ValueError, match="nope"):
        load_floorplan("nope", 100.0)
    with pytest.raises(ValueError, match="not found"):
        load_floorplan(str(Path(write_floorplan("x: 1")).with_name("missing.yaml")), 100.0)


# ------------------------------------------------------------------- segments
def _t(*xy):
    return torch.tensor(xy, dtype=torch.float32)


@pytest.mark.parametrize(
    "p0, p1, q0, q1, expected",
    [
        ((0, 0), (2, 2), (0, 2), (2, 0), True),  # crossing
        ((0, 0), (1, 1), (1, 1), (2, 0), True),  # touching at an end point
        ((0, 0), (2, 0), (1, 0), (1, 1), True),  # T: an end point on the other segment
        ((0, 0), (2, 0), (0, 1), (2, 1), False),  # parallel
        ((0, 0), (2, 0), (1, 0), (3, 0), True),  # collinear, overlapping
        ((0, 0), (1, 0), (2, 0), (3, 0), False),  # collinear, disjoint
        ((0, 0), (1, 1), (2, 2), (3, 3), False),  # collinear on a diagonal, disjoint
        ((0, 0), (3, 3), (1, 1), (2, 2), True),  # collinear, one inside the other
        ((0, 0), (1, 0), (1.001, -1), (1.001, 1), False),  # near miss
        ((0, 0), (1, 0), (2, -1), (2, 1), False),  # the lines cross, the segments do not
        ((1, 1), (1, 1), (0, 0), (2, 2), True),  # a point on a segment
        ((1, 2), (1, 2), (0, 0), (2, 2), False),  # a point off it
    ],
)
def test_segments_intersect_hand_cases(p0, p1, q0, q1, expected):
    for a, b, c, d in ((p0, p1, q0, q1), (q0, q1, p0, p1), (p1, p0, q1, q0)):  # symmetric in order and direction
        assert bool(segments_intersect(_t(*a), _t(*b), _t(*c), _t(*d))) is expected


def _exact_intersect(p0, p1, q0, q1) -> bool:
    """Independent reference in exact rationals: parametric solve, or interval overlap if collinear."""
    p0, p1, q0, q1 = ([Fraction(v) for v in pt] for pt in (p0, p1, q0, q1))
    d = (p1[0] - p0[0], p1[1] - p0[1])
    e = (q1[0] - q0[0], q1[1] - q0[1])
    w = (q0[0] - p0[0], q0[1] - p0[1])
    cross = lambda a, b: a[0] * b[1] - a[1] * b[0]  # noqa: E731
    denom = cross(d, e)
    if denom != 0:
        t, s = cross(w, e) / denom, cross(w, d) / denom
        return 0 <= t <= 1 and 0 <= s <= 1
    if cross(w, d) != 0 or cross(w, e) != 0:
        return False  # parallel, not on one line
    axis = d if d != (0, 0) else e
    if axis == (0, 0):
        return p0 == q0  # two points
    proj = lambda pt: (pt[0] - p0[0]) * axis[0] + (pt[1] - p0[1]) * axis[1]  # noqa: E731
    a, b = sorted((proj(p0), proj(p1)))
    c, dd = sorted((proj(q0), proj(q1)))
    return max(a, c) <= min(b, dd)


@PROPERTY
@given(st.lists(st.tuples(*[st.integers(-4, 4)] * 8), min_size=1, max_size=60))
def test_segments_intersect_matches_exact_reference(rows):
    x = torch.tensor(rows, dtype=torch.float32)
    got = segments_intersect(x[:, 0:2], x[:, 2:4], x[:, 4:6], x[:, 6:8])
    expected = [_exact_intersect(r[0:2], r[2:4], r[4:6], r[6:8]) for r in rows]
    assert got.tolist() == expected


# --------------------------------------------------------------------- motion
def test_moves_have_the_right_length_and_direction():
    start = torch.full((9, 2), 50.0)
    for num_actions in (5, 9):
        action = torch.arange(num_actions)
        new, crashed, flown = move_uavs(start[:num_actions], action, action_directions(num_actions), 3.0, NO_WALLS, 100.0)
        expected = torch.tensor([HAND_DIRECTIONS[a] for a in range(num_actions)], dtype=torch.float32) * 3.0 + 50.0
        torch.testing.assert_close(new, expected)
        assert not crashed.any()
        torch.testing.assert_close(flown, torch.tensor([0.0] + [3.0] * (num_actions - 1)))
    np.testing.assert_allclose(torch.linalg.vector_norm(action_directions(9), dim=-1).numpy(), [0] + [1] * 8, atol=1e-7)


def test_moves_out_of_the_area_are_cancelled_and_flagged():
    start = torch.tensor([[1.0, 50.0], [50.0, 99.0], [0.5, 0.5], [97.0, 50.0], [99.0, 99.0], [0.0, 0.0]])
    action = torch.tensor([4, 1, 7, 2, 5, 0])  # W, N, SW, E to exactly the border, NE, hover at a corner
    new, crashed, flown = move_uavs(start, action, action_directions(9), 3.0, NO_WALLS, 100.0)
    assert crashed.tolist() == [True, True, True, False, True, False]
    torch.testing.assert_close(new[[0, 1, 2, 4, 5]], start[[0, 1, 2, 4, 5]])
    torch.testing.assert_close(new[3], torch.tensor([100.0, 50.0]))  # the area is closed: the border is inside
    assert flown.tolist() == [0.0, 0.0, 0.0, 3.0, 0.0, 0.0]


def test_moves_into_walls_are_cancelled_and_flagged():
    walls = torch.tensor([[10.0, 0.0, 10.0, 100.0]])  # x = 10
    start = torch.tensor([[9.0, 50.0], [9.0, 50.0], [7.0, 50.0], [5.0, 50.0], [9.5, 50.0], [9.5, 50.0]])
    action = torch.tensor([2, 4, 2, 2, 0, 1])  # E into it, W away, E to touch it, E long jump, hover, N along it
    steps = torch.tensor([3.0, 3.0, 3.0, 50.0, 3.0, 3.0])
    new, crashed, flown = move_by(start, action_directions(5)[action] * steps[:, None], walls, 100.0)
    assert crashed.tolist() == [True, False, True, True, False, False]
    torch.testing.assert_close(new, torch.tensor([[9.0, 50.0], [6.0, 50.0], [7.0, 50.0], [5.0, 50.0], [9.5, 50.0], [9.5, 53.0]]))
    torch.testing.assert_close(flown, torch.tensor([0.0, 3.0, 0.0, 0.0, 0.0, 3.0]))
    # a huge speed: the target (55, 50) is free, but the segment jumps over the wall
    new, crashed, _ = move_uavs(torch.tensor([[5.0, 50.0]]), torch.tensor([2]), action_directions(5), 50.0, walls, 100.0)
    assert crashed.item() and new.tolist() == [[5.0, 50.0]]


def test_motion_accepts_leading_batch_dims():
    start = torch.full((2, 3, 4, 2), 50.0)
    action = torch.tensor([1, 2, 3, 4]).expand(2, 3, 4)
    new, crashed, flown = move_uavs(start, action, action_directions(5), 2.0, torch.tensor([[51.0, 0.0, 51.0, 100.0]]), 100.0)
    assert new.shape == (2, 3, 4, 2) and crashed.shape == flown.shape == (2, 3, 4)
    assert crashed[..., 1].all() and not crashed[..., [0, 2, 3]].any()  # only east hits the wall at x = 51


def test_continuous_displacement():
    action = torch.tensor([[0.0, 1.0], [math.pi / 2, 0.5], [-math.pi, 0.25], [1.0, 0.0]])
    got = continuous_displacement_m(action, 4.0)
    torch.testing.assert_close(got, torch.tensor([[4.0, 0.0], [0.0, 2.0], [-1.0, 0.0], [0.0, 0.0]]), atol=1e-6, rtol=0)


def _point_segment_distance(p, a, b):
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _move_wall_geometry(p, q, walls):
    """Float64 reference for moves p -> q [N, 2] against walls [W, 4]: (proper crossing, distance) [N, W].

    A proper crossing leaves both end points of both segments at least 1 mm from the crossing point.
    """
    p, q = p[:, None, :], q[:, None, :]
    a, b = walls[None, :, :2], walls[None, :, 2:]
    d, e, w = q - p, b - a, a - p
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]  # noqa: E731
    denom = cross(d, e)
    safe = np.where(np.abs(denom) > 1e-12, denom, 1.0)
    t, s = cross(w, e) / safe, cross(w, d) / safe
    len_d, len_e = np.linalg.norm(d, axis=-1), np.linalg.norm(e, axis=-1)
    margin = 1e-3
    proper = (np.abs(denom) > 1e-12) & (t * len_d > margin) & ((1 - t) * len_d > margin) & (s * len_e > margin) & ((1 - s) * len_e > margin)
    hit = (np.abs(denom) > 1e-12) & (t >= 0) & (t <= 1) & (s >= 0) & (s <= 1)
    dist = np.minimum.reduce([
        _point_segment_distance(p, a, b), _point_segment_distance(q, a, b),
        _point_segment_distance(a, p, q), _point_segment_distance(b, p, q),
    ])
    return proper, np.where(hit, 0.0, dist)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(
    name=st.sampled_from(["open", "paper_hall", "maze"]),
    num_actions=st.sampled_from([5, 9]),
    step_m=st.sampled_from([0.5, 10 / 3.6, 15.625, 60.0, 137.0, 400.0]),
    seed=st.integers(0, 2**31 - 1),
)
def test_random_walks_never_cross_walls_or_leave_the_area(name, num_actions, step_m, seed):
    area = 500.0
    walls = load_floorplan(name, area).walls_m
    walls64 = walls.double().numpy()
    rng = np.random.default_rng(seed)
    n = 48
    start = rng.uniform(0, area, size=(4 * n, 2))
    if len(walls64):  # start clear of the walls
        start = start[_move_wall_geometry(start, start, walls64)[1].min(-1) > 1e-2]
    position = torch.tensor(start[:n], dtype=torch.float32)
    directions = action_directions(num_actions)
    g = torch.Generator().manual_seed(seed)
    for _ in range(40):
        action = torch.randint(0, num_actions, (len(position),), generator=g)
        new, crashed, flown = move_uavs(position, action, directions, step_m, walls, area)
        p, q = position.double().numpy(), new.double().numpy()
        target = p + np.array([HAND_DIRECTIONS[a] for a in action.tolist()]) * step_m
        moved = (action != 0) & ~crashed
        # inside the closed area, never through a wall (checked by the code's own test and a float64 one)
        assert (q >= 0).all() and (q <= area).all()
        assert not crosses_walls(position[moved], new[moved], walls).any()
        if len(walls64):
            proper, _ = _move_wall_geometry(p[moved.numpy()], q[moved.numpy()], walls64)
            assert not proper.any()
        # accepted moves go exactly step_m along the action's direction; cancelled ones stay put
        np.testing.assert_allclose(q[moved.numpy()], target[moved.numpy()], atol=1e-3)
        np.testing.assert_allclose(q[~moved.numpy()], p[~moved.numpy()], atol=0)
        np.testing.assert_allclose(flown.numpy(), np.where(moved.numpy(), step_m, 0.0), rtol=1e-6)
        # a UAV is flagged only when its intended move leaves the area or comes within 1 mm of a wall
        outside = ((target < 0) | (target > area)).any(-1)
        near_wall = (
            _move_wall_geometry(p, target, walls64)[1].min(-1) < 1e-3 if len(walls64) else np.zeros(len(p), bool)
        )
        assert not (crashed.numpy() & ~outside & ~near_wall).any()
        # and every move that leaves the area or properly crosses a wall is flagged
        if len(walls64):
            must_crash = outside | _move_wall_geometry(p, target, walls64)[0].any(-1)
        else:
            must_crash = outside
        assert crashed.numpy()[must_crash & (action.numpy() != 0)].all()
        position = new


# ------------------------------------------------------------------- coverage
def _zones(*col_row, g=8):
    return {r * g + c for c, r in col_row}


def _covered_set(position, table, link_ok=None):
    position = torch.tensor(position, dtype=torch.float32).reshape(1, -1, 2)
    link = torch.ones(position.shape[:2], dtype=torch.bool) if link_ok is None else torch.tensor([link_ok])
    covered, share = covered_zones(position, link, table)
    return set(torch.nonzero(covered[0]).flatten().tolist()), share[0]


def test_zone_centres_and_zone_of():
    centres = zone_centres_m(100.0, 4)  # zones of 25 m
    assert centres.shape == (16, 2)
    assert centres[6].tolist() == [62.5, 37.5]  # m = 6: row 1, column 2
    col, row = zone_of(torch.tensor([[62.5, 37.5], [0.0, 0.0], [100.0, 100.0], [24.99, 25.0]]), 25.0, 4)
    assert col.tolist() == [2, 0, 3, 0] and row.tolist() == [1, 0, 3, 1]


def test_coverage_disk_on_the_open_floor():
    z = 12.5  # area 100, 8 x 8 zones
    centre = (3.5 * z, 4.5 * z)  # the centre of zone (col 3, row 4)
    one = coverage_table(NO_WALLS, 100.0, 8, 1.0 * z)
    covered, share = _covered_set([centre], one)
    assert covered == _zones((3, 4), (2, 4), (4, 4), (3, 3), (3, 5))  # centre and 4 neighbours: distance <= R_c
    assert share.tolist() == [5.0]
    one_and_half = coverage_table(NO_WALLS, 100.0, 8, 1.5 * z)
    assert _covered_set([centre], one_and_half)[0] == {r * 8 + c for c in (2, 3, 4) for r in (3, 4, 5)}
    # the disk is clipped at the hall's edge
    assert _covered_set([(0.5 * z, 0.5 * z)], one)[0] == _zones((0, 0), (1, 0), (0, 1))
    # distance is measured from the UAV itself: 5 m east of the centre only reaches the zone to the east
    assert _covered_set([(centre[0] + 5.0, centre[1])], one)[0] == _zones((3, 4), (4, 4))
    # a UAV without a link covers nothing
    assert _covered_set([centre], one_and_half, link_ok=[False])[0] == set()


def test_coverage_shares_split_zones_between_uavs():
    z = 12.5
    table = coverage_table(NO_WALLS, 100.0, 8, z)
    covered, share = _covered_set([(3.5 * z, 4.5 * z), (4.5 * z, 4.5 * z), (0.5 * z, 0.5 * z)], table, [True, True, False])
    assert covered == _zones((3, 4), (2, 4), (4, 4), (3, 3), (3, 5), (5, 4), (4, 3), (4, 5))
    # two zones are covered by both UAVs: 3 + 2 * 1/2 each; the UAV without a link gets nothing
    assert share.tolist() == [4.0, 4.0, 0.0]


def test_a_wall_blocks_coverage(write_floorplan):
    z = 12.5
    path = write_floorplan({"area_m": 100, "walls": [[50, 25, 50, 75]]})  # x = 50 between columns 3 and 4, rows 2-5
    walls = load_floorplan(path, 100.0).walls_m
    table = coverage_table(walls, 100.0, 8, 1.5 * z)
    covered, _ = _covered_set([(3.5 * z, 4.5 * z)], table)
    assert covered == {r * 8 + c for c in (2, 3) for r in (3, 4, 5)}  # column 4 is behind the wall
    # below the wall's end (rows 0-1) nothing is blocked
    assert _covered_set([(3.5 * z, 0.5 * z)], table)[0] == {r * 8 + c for c in (2, 3, 4) for r in (0, 1)}


def test_wall_visibility_is_judged_from_the_uav_itself(write_floorplan):
    z = 12.5
    walls = load_floorplan(write_floorplan({"area_m": 100, "walls": [[50, 25, 50, 75]]}), 100.0).walls_m
    table = coverage_table(walls, 100.0, 8, 2.5 * z)
    # UAV at (49.5, 36) in zone (3, 2); zone (4, 0) has centre (56.25, 6.25), 30.5 m away. The segment
    # between them crosses x = 50 at y = 33.8, on the wall: zone (4, 0) must not be covered.
    uav, target = torch.tensor([49.5, 36.0]), torch.tensor([4.5 * z, 0.5 * z])
    assert crosses_walls(uav, target, walls) and torch.linalg.vector_norm(uav - target) <= 2.5 * z
    assert 0 * 8 + 4 not in _covered_set([uav.tolist()], table)[0]
    # UAV at (49, 14) in zone (3, 1); zone (4, 2) has centre (56.25, 31.25): the segment passes below the
    # wall's end (x = 50 at y = 16.4), so zone (4, 2) is covered
    uav, target = torch.tensor([49.0, 14.0]), torch.tensor([4.5 * z, 2.5 * z])
    assert not crosses_walls(uav, target, walls)
    assert 2 * 8 + 4 in _covered_set([uav.tolist()], table)[0]


def test_covering_mask_accepts_leading_batch_dims():
    table = coverage_table(NO_WALLS, 100.0, 8, 12.5)
    position = torch.full((2, 3, 4, 2), 43.75)
    covers, zone = covering_mask(position, torch.ones(2, 3, 4, dtype=torch.bool), table)
    assert covers.shape == zone.shape and covers.shape[:3] == (2, 3, 4)
    assert (covers.sum(-1) == 5).all()


def test_jain_fairness_hand_vectors():
    r = torch.tensor([[1.0, 1.0, 1.0, 1.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.5, 0.5, 0.0, 0.0]])
    torch.testing.assert_close(jain_fairness(r), torch.tensor([1.0, 0.25, 0.0, 0.5]))
    torch.testing.assert_close(jain_fairness(torch.tensor([1.0, 2.0, 3.0])), torch.tensor(36.0 / 42.0))
    # the coverage score r_m = F_m / T over T = 4 slots, zone 0 covered 4 times, zone 1 twice, zone 2 never
    covered_slots = torch.tensor([[1, 1, 0], [1, 0, 0], [1, 1, 0], [1, 0, 0]], dtype=torch.float32)
    score = covered_slots.sum(0) / 4
    assert score.tolist() == [1.0, 0.5, 0.0]
    torch.testing.assert_close(jain_fairness(score), torch.tensor(1.5**2 / (3 * 1.25)))


@pytest.mark.parametrize("name", ["paper_hall", "maze"])
def test_coverage_matches_brute_force_line_of_sight(name):
    """Every UAV against every zone centre, each segment tested against every wall (design section 4)."""
    area, g, rc = 500.0, 32, 3 * 500.0 / 32
    walls = load_floorplan(name, area).walls_m
    table = coverage_table(walls, area, g, rc)
    gen = torch.Generator().manual_seed(0)
    position = torch.rand(64, 2, generator=gen) * area
    # cluster half the UAVs around wall ends, where visibility varies inside a zone
    ends = torch.cat([walls[:, :2], walls[:, 2:]])
    position[:32] = (ends[torch.randint(len(ends), (32,), generator=gen)] + torch.randn(32, 2, generator=gen) * 8).clamp(0, area)
    centres = zone_centres_m(area, g)
    near = torch.linalg.vector_norm(position[:, None, :] - centres[None], dim=-1) <= rc
    sees = ~crosses_walls(position[:, None, :].expand(-1, len(centres), -1), centres[None].expand(len(position), -1, -1), walls)
    expected = near & sees
    covers, zone = covering_mask(position, torch.ones(len(position), dtype=torch.bool), table)
    got = torch.zeros(len(position), g * g + 1, dtype=torch.bool).scatter_(1, zone, covers)[:, : g * g]
    assert torch.equal(got, expected)

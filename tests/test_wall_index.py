"""The per-plan wall index (``world.wall_index``) against every wall: the same answers for moves of
at most its reach, from points around every wall end, on built-in, generated and random YAML plans."""

import math

import pytest
import torch
import yaml

from uav_torchrl.world import (
    available_floorplans,
    crosses_walls,
    first_wall_hit_fraction,
    legal_moves,
    load_floorplan,
    action_directions,
    wall_index,
)
from uav_torchrl.world.generate import plan_pool

AREA_M, GRID, REACH_M = 500.0, 32, 500.0 / 180  # the paper preset's hall, zones and step


def moves_around_wall_ends(walls_m: torch.Tensor, per_end: int, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Starts within 2 reaches of every wall end (and some exactly on zone borders) and ends at most
    REACH_M away in a random direction (a third of them exactly REACH_M): [N, 2] each."""
    ends = walls_m[~torch.isnan(walls_m[:, 0])].reshape(-1, 2)  # every end point
    centre = ends.repeat_interleave(per_end, 0)
    start = centre + (torch.rand(centre.shape, generator=gen) - 0.5) * 4 * REACH_M
    on_border = torch.rand(len(start), generator=gen) < 0.2  # snap one coordinate to a zone border
    start[on_border, 0] = torch.round(start[on_border, 0] / (AREA_M / GRID)) * (AREA_M / GRID)
    start = start.clamp(0.0, AREA_M)
    angle = torch.rand(len(start), generator=gen) * 2 * math.pi
    length = torch.where(torch.rand(len(start), generator=gen) < 1 / 3, REACH_M, torch.rand(len(start), generator=gen) * REACH_M)
    end = start + length[:, None] * torch.stack([torch.cos(angle), torch.sin(angle)], -1)
    return start, end


def random_yaml_plan(tmp_path, seed: int) -> torch.Tensor:
    """A random plan of 12 walls (axis-aligned and oblique) written as YAML and loaded as a user's file."""
    gen = torch.Generator().manual_seed(seed)
    walls = []
    while len(walls) < 12:
        w = (torch.rand(4, generator=gen) * AREA_M).tolist()
        if len(walls) % 3 == 0:
            w[3] = w[1]  # horizontal
        elif len(walls) % 3 == 1:
            w[2] = w[0]  # vertical
        corner_far = all(math.dist(p, c) > 40 for p in (w[:2], w[2:]) for c in ((0, 0), (AREA_M, AREA_M)))
        if corner_far and math.dist(w[:2], w[2:]) > 1:
            walls.append([round(v, 3) for v in w])
    path = tmp_path / f"random_{seed}.yaml"
    path.write_text(yaml.safe_dump({"area_m": AREA_M, "walls": walls}))
    return load_floorplan(str(path), AREA_M).walls_m


def check_one_plan(walls_m: torch.Tensor, seed: int) -> None:
    gen = torch.Generator().manual_seed(seed)
    index = wall_index(walls_m, AREA_M, GRID, REACH_M)
    start, end = moves_around_wall_ends(walls_m, 40, gen)
    walls = walls_m[~torch.isnan(walls_m[:, 0])]
    expected = crosses_walls(start, end, walls)
    assert 0.05 < expected.float().mean() < 0.95  # both answers are exercised
    assert torch.equal(crosses_walls(start, end, index), expected)
    assert torch.equal(first_wall_hit_fraction(start, end, index), first_wall_hit_fraction(start, end, walls))
    position = start[None]  # [1, N, 2]: the mask over the nine moves of REACH_M
    directions = action_directions(9)
    assert torch.equal(legal_moves(position, directions, REACH_M, index, AREA_M),
                       legal_moves(position, directions, REACH_M, walls, AREA_M))


@pytest.mark.parametrize("name", available_floorplans())
def test_index_equals_all_walls_on_builtin_plans(name):
    walls_m = load_floorplan(name, AREA_M).walls_m
    if len(walls_m) == 0:
        index = wall_index(walls_m, AREA_M, GRID, REACH_M)
        start = torch.rand(50, 2) * AREA_M
        assert not crosses_walls(start, start + 1.0, index).any()
        return
    check_one_plan(walls_m, seed=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_index_equals_all_walls_on_random_yaml_plans(tmp_path, seed):
    check_one_plan(random_yaml_plan(tmp_path, seed), seed=seed)


def test_index_equals_all_walls_on_a_generated_pool_one_plan_per_scenario():
    pool = plan_pool(4, 3, AREA_M, GRID, 40.0)
    index = wall_index(pool.walls_m, AREA_M, GRID, REACH_M)
    gen = torch.Generator().manual_seed(4)
    per_plan = [moves_around_wall_ends(w, 4, gen) for w in pool.walls_m]
    n = min(len(s) for s, _ in per_plan)
    start = torch.stack([s[:n] for s, _ in per_plan])  # [P, N, 2]: scenario b flies in plan b
    end = torch.stack([e[:n] for _, e in per_plan])
    plans = torch.arange(pool.size)
    expected = crosses_walls(start, end, pool.walls_m)  # [P, W, 4], NaN-padded
    assert 0.05 < expected.float().mean() < 0.95
    assert torch.equal(crosses_walls(start, end, index.for_plans(plans)), expected)
    # another plan's index answers differently: the plan really is looked up per scenario
    assert not torch.equal(crosses_walls(start, end, index.for_plans(plans.roll(1))), expected)
    for b in range(pool.size):
        check_one_plan(pool.walls_m[b], seed=b)


def test_index_keeps_few_walls_per_zone():
    """On paper_hall every zone lists at most 2 of the 10 walls (the pruning is real)."""
    walls_m = load_floorplan("paper_hall", AREA_M).walls_m
    index = wall_index(walls_m, AREA_M, GRID, REACH_M)
    assert index.zone_walls_m.shape == (GRID * GRID, 2, 4) and len(walls_m) == 10


@pytest.mark.parametrize("wall_rule", ["cancel", "clip"])
def test_env_moves_on_generated_plans_equal_the_all_walls_moves(wall_rule):
    """The env's continuous moves (both wall rules) through the index equal move_by / clip_move
    against every wall of each scenario's plan (before the index, clip fell back to cancel there)."""
    from uav_torchrl.envs import UAVNavigationEnv
    from uav_torchrl.world import clip_move, continuous_displacement_m, move_by

    env = UAVNavigationEnv(num_envs=4, num_uavs=8, floorplan="generated", plan_pool_size=3, seed=2,
                           action_mode="continuous", wall_rule=wall_rule, start="random")
    env.reset()
    gen = torch.Generator().manual_seed(0)
    walls = env.walls_m  # [4, W, 4]: each scenario's plan, NaN-padded
    pick = torch.randint(0, 12, (4, 8), generator=gen)  # generated plans hold more than 12 walls
    w = walls[torch.arange(4)[:, None], pick]
    on_wall = w[..., :2] + torch.rand(4, 8, 1, generator=gen) * (w[..., 2:] - w[..., :2])
    position = (on_wall + (torch.rand(4, 8, 2, generator=gen) - 0.5) * 4.0).clamp(0.0, env.config.area_m)
    action = torch.stack([(torch.rand(4, 8, generator=gen) * 2 - 1) * math.pi, torch.rand(4, 8, generator=gen)], -1)
    c = env.config
    mover = clip_move if wall_rule == "clip" else move_by
    expected = mover(position, continuous_displacement_m(action, c.step_length_m), env.walls_m, c.area_m)
    assert expected[1].float().mean() > 0.1  # many of these moves meet a wall
    for got, want in zip(env._move(position, action), expected):
        assert torch.equal(got, want)

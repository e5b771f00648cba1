"""Baselines and the coverage upper bound, against hand-built cases and theory."""

import math

import pytest
import torch

from uav_torchrl import physics
from uav_torchrl.baselines import (
    BASELINES,
    coverage_upper_bound,
    evolve_targets,
    los_sinr,
    make_baseline,
    register_baseline,
    zone_graph,
)
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.evaluation import evaluate_policy, run_episode
from uav_torchrl.world import crosses_walls

# K = 8 UAVs in the walled paper hall, 10 m moves, 40-step episodes
SMALL = UAVEnvConfig.paper(num_uavs=8, num_antennas=32, speed_kmh=36.0, episode_steps=40)
NAMES = ["random", "greedy", "lloyd", "evolutionary", "frontier"]
SEEDS = [0, 1]


@pytest.fixture(scope="module")
def evaluations():
    env = UAVNavigationEnv(SMALL, num_envs=1, seed=0)
    return {name: evaluate_policy(make_baseline(name, env), SMALL, SEEDS) for name in NAMES}


@pytest.fixture(scope="module")
def bound():
    return coverage_upper_bound(SMALL, seed=0, rounds=2, link_draws=2)


def test_registry():
    assert set(NAMES) <= set(BASELINES)
    with pytest.raises(ValueError, match="unknown baseline"):
        make_baseline("silhouette", UAVNavigationEnv(SMALL))
    with pytest.raises(ValueError, match="already registered"):
        register_baseline("random", BASELINES["random"])


def test_hops_open_floor_is_manhattan():
    g = zone_graph(UAVEnvConfig.paper(floorplan="open", grid_size=8))
    idx = torch.arange(64)
    r, c = idx // 8, idx % 8
    manhattan = (r[:, None] - r).abs() + (c[:, None] - c).abs()
    assert torch.equal(g.hops, manhattan.float())


def test_hops_go_around_walls():
    # paper hall: zones (row 0, col 15) and (row 0, col 16) touch across the wall x = 250; the
    # nearest doorway in it spans rows 7-8, so the path is 7 up, 1 across, 7 down = 15 hops
    g = zone_graph(UAVEnvConfig.paper())
    assert g.hops[15, 16] == 15
    assert g.hops[15, 14] == 1


def test_los_sinr_single_uav_hand_computed():
    # one UAV, one BS: SINR = p Nt beta (1 + 1 / ((kappa + 1) Nt)) / noise, p = the whole 20 W
    cfg = UAVEnvConfig.paper(num_uavs=1, num_bs=1)
    pos = torch.tensor([[[300.0, 400.0]]])
    d = math.sqrt(300.0**2 + 400.0**2 + 10.0**2)
    beta = 10 ** (-(20 * math.log10(4 * math.pi / (physics.SPEED_OF_LIGHT_M_S / 2.4e9)) + 38 * math.log10(d)) / 10)
    noise = 10 ** ((-174 + 10 * math.log10(20e6) + 9 - 30) / 10)
    kappa = 10 ** 0.6
    expected = 20.0 * 128 * beta * (1 + 1 / ((kappa + 1) * 128)) / noise
    assert float(los_sinr(pos, cfg)[0, 0]) == pytest.approx(expected, rel=1e-4)


def test_upper_bound_solves_known_optimum():
    # open 6 x 6 grid of 83.3 m zones, 4 UAVs, range 120 m: a UAV at a zone centre covers at most its
    # 3 x 3 block (diagonal 117.9 m < 120 m < 166.7 m), so full coverage needs the 4 disjoint blocks
    # centred on zones (1,1), (1,4), (4,1), (4,4), the unique optimum; links never fail at -50 dB
    cfg = UAVEnvConfig.paper(
        floorplan="open", grid_size=6, num_uavs=4, num_antennas=16, coverage_range_m=120.0,
        sinr_threshold_db=-50.0, episode_steps=20,
    )
    result = coverage_upper_bound(cfg, rounds=1, link_draws=2)
    assert result["coverage_score"] == pytest.approx(1.0)
    assert sorted(result["zones"].tolist()) == [1 * 6 + 1, 1 * 6 + 4, 4 * 6 + 1, 4 * 6 + 4]


def test_upper_bound_above_every_policy(evaluations, bound):
    assert 0.0 < bound["coverage_score"] <= bound["link_free_coverage"] + 1e-6
    for name, result in evaluations.items():
        for seed, score in zip(SEEDS, result["per_seed"]["coverage_score"]):
            assert score <= bound["coverage_score"], (name, seed, score, bound["coverage_score"])


def test_lloyd_beats_random(evaluations):
    lloyd, rand = evaluations["lloyd"]["per_seed"], evaluations["random"]["per_seed"]
    for a, b in zip(lloyd["coverage_score"], rand["coverage_score"]):
        assert a > b


def test_ga_best_fitness_never_decreases():
    env = UAVNavigationEnv(SMALL, num_envs=3, seed=4)
    start = env.reset()["agents", "position_m"]
    gen = torch.Generator().manual_seed(0)
    best, history = evolve_targets(start, zone_graph(SMALL), SMALL, gen, population=32, generations=25)
    assert history.shape == (26, 3) and best.shape == (3, 8, 2)
    assert bool((history[1:] >= history[:-1]).all())
    assert bool((history[-1] > history[0]).all())


@pytest.mark.parametrize("floorplan", ["paper_hall", "maze"])
def test_no_baseline_drives_through_a_wall(floorplan):
    cfg = SMALL.replace(floorplan=floorplan, episode_steps=30)
    env = UAVNavigationEnv(cfg, num_envs=2, seed=5)
    for name in NAMES:
        policy = make_baseline(name, env)
        result = run_episode(policy, env)  # batched over the two scenarios
        pos = result["positions_m"]  # [T + 1, B, K, 2]
        assert not bool(crosses_walls(pos[:-1], pos[1:], env.walls_m).any()), name
        assert bool(((pos >= 0) & (pos <= cfg.area_m)).all()), name
        if name != "random":  # the planners never even command a move into a wall
            assert bool((result["crash_rate"] == 0).all()), name
        if name in ("lloyd", "evolutionary", "frontier"):
            assert bool((result["energy_m"] > 0).all()), name  # and they do move

"""floorplan="generated": one plan per scenario in motion, crashes, masks, coverage, map and baselines.

Hand cases put two scenarios on two hand-drawn plans (``make_plan_pool`` + ``set_plan_pool``) and
check each scenario against its own plan with geometry written here (float64 segment tests).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from uav_torchrl.baselines import env_zone_graph, make_baseline
from uav_torchrl.envs import UAVNavigationEnv
from uav_torchrl.world import Floorplan, crosses_walls
from uav_torchrl.world.generate import generate_floorplan, make_plan_pool, pool_seeds

# plan A: a vertical wall x = 250 for y in [100, 400]; plan B: a horizontal wall y = 250 for
# x in [100, 400] and a short vertical one (so the two plans have 1 and 2 walls: NaN padding)
PLAN_A = Floorplan("A", 500.0, torch.tensor([[250.0, 100.0, 250.0, 400.0]]))
PLAN_B = Floorplan("B", 500.0, torch.tensor([[100.0, 250.0, 400.0, 250.0], [400.0, 50.0, 400.0, 150.0]]))
RANGE_M = 3 * 500.0 / 32


def _touches(p0, p1, walls: np.ndarray) -> np.ndarray:
    """Closed segments p0-p1 [N, 2] touch any wall [W, 4]: bool [N] (float64, collinear overlap included)."""
    p0, p1 = np.asarray(p0, float)[:, None, :], np.asarray(p1, float)[:, None, :]
    if len(walls) == 0:
        return np.zeros(p0.shape[0], bool)
    q0, q1 = walls[None, :, :2], walls[None, :, 2:]

    def orient(a, b, c):
        return np.sign((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))

    def on(a, b, c):
        return ((np.minimum(a, b) <= c) & (c <= np.maximum(a, b))).all(-1)

    o1, o2, o3, o4 = orient(p0, p1, q0), orient(p0, p1, q1), orient(q0, q1, p0), orient(q0, q1, p1)
    proper = (o1 != o2) & (o3 != o4)
    collinear = ((o1 == 0) & on(p0, p1, q0)) | ((o2 == 0) & on(p0, p1, q1)) | ((o3 == 0) & on(q0, q1, p0)) | (
        (o4 == 0) & on(q0, q1, p1)
    )
    return (proper | collinear).any(-1)


def hand_env(**overrides) -> UAVNavigationEnv:
    env = UAVNavigationEnv(num_envs=2, num_uavs=2, floorplan="generated", plan_pool_size=2, seed=0, **overrides)
    env.set_plan_pool(make_plan_pool([PLAN_A, PLAN_B], 32, RANGE_M))
    return env


def start(env, positions, plans=(0, 1)):
    td = TensorDict(
        {"plan_index": torch.tensor(plans), "agents": TensorDict({"position_m": torch.tensor(positions)}, [2, 2])}, [2]
    )
    return env.reset(td)


def test_crashes_and_masks_follow_each_scenarios_plan():
    env = hand_env()
    # UAV 0 just west of x = 250, UAV 1 just south of y = 250, in both scenarios
    td = start(env, [[[248.5, 200.0], [200.0, 248.5]]] * 2)
    assert td["plan_index"].tolist() == [0, 1]
    assert env.walls_m.shape == (2, 2, 4) and torch.isnan(env.walls_m[0, 1]).all()
    mask = td["agents", "action_mask"]  # actions: 0 hover, 1 N, 2 E, 3 S, 4 W
    assert mask[0, 0].tolist() == [True, True, False, True, True]  # plan A: east crosses x = 250
    assert mask[1, 0].tolist() == [True] * 5
    assert mask[0, 1].tolist() == [True] * 5
    assert mask[1, 1].tolist() == [True, False, True, True, True]  # plan B: north crosses y = 250
    td["agents", "action"] = torch.tensor([[2, 1], [2, 1]])
    out = env.step(td)["next"]
    assert out["agents", "crashed"].tolist() == [[True, False], [False, True]]
    step = env.config.step_length_m
    expected = torch.tensor([[[248.5, 200.0], [200.0, 248.5 + step]], [[248.5 + step, 200.0], [200.0, 248.5]]])
    assert torch.allclose(out["agents", "position_m"], expected)


def test_coverage_uses_each_scenarios_plan():
    env = hand_env(sinr_threshold_db=-200.0)  # every link holds: coverage is pure geometry
    positions = [[[240.0, 200.0], [100.0, 100.0]]] * 2  # UAV 0 10 m west of plan A's wall, 50 m below plan B's
    td = start(env, positions)
    td["agents", "action"] = torch.zeros(2, 2, dtype=torch.long)
    out = env.step(td)["next"]
    g, zone = 32, 500.0 / 32
    c = (np.arange(g) + 0.5) * zone
    centres = np.stack(np.meshgrid(c, c, indexing="xy"), -1).reshape(-1, 2)  # zone m = row * G + col
    counts = []
    for b, plan in enumerate((PLAN_A, PLAN_B)):
        covered = np.zeros(g * g, bool)
        for p in np.array(positions[b]):
            near = np.linalg.norm(centres - p, axis=-1) <= RANGE_M
            covered |= near & ~_touches(np.broadcast_to(p, centres.shape), centres, plan.walls_m.double().numpy())
        counts.append(covered.sum())
        assert out["coverage"][b, 0].item() == pytest.approx(covered.mean(), abs=1e-6)
    assert counts[0] != counts[1]  # the two plans hide different zones from the same UAVs


def test_map_wall_channel_and_zone_graph_are_per_scenario():
    env = hand_env(observation="map")
    td = start(env, [[[20.0, 20.0], [480.0, 480.0]]] * 2)
    walls = td["observation"][:, 0]  # [B, G, G]: zone (row, col) codes its east / north borders
    # plan A: the border between columns 15 and 16 carries a wall on rows 7..24 (y 100..400)
    assert (walls[0, 7:25, 15] > 0).all() and (walls[0, :6, 15] == 0).all()
    assert (walls[1, 7:15, 15] == 0).all()  # plan B has no wall there (row 15 holds its own wall's north border)
    assert (walls[1, 15, 7:25] > 0).all() and (walls[0, 15, 7:15] == 0).all()
    graph = env_zone_graph(env).for_plans(td["plan_index"])
    west, east = 12 * 32 + 15, 12 * 32 + 16  # two zones either side of x = 250 at y = 195 m
    # plan A: round the wall's lower end (rows 12 -> 5, across, 5 -> 12); plan B: neighbours
    assert graph.hops[0, west, east].item() == 15 and graph.hops[1, west, east].item() == 1
    geo = graph.geodesic_m(graph.centres_m[[west, west]][:, None, :])[:, 0, east]
    assert geo.tolist() == pytest.approx([15 * 500.0 / 32, 500.0 / 32])


def test_plan_graph_is_that_plans_own_graph():
    graph = env_zone_graph(hand_env())
    west, east = 12 * 32 + 15, 12 * 32 + 16  # either side of plan A's wall x = 250 at y = 195 m
    a, b = graph.plan_graph(0), graph.plan_graph(1)
    assert not a.stacked and not b.stacked
    assert a.hops[west, east].item() == 15 and b.hops[west, east].item() == 1  # round the wall / neighbours
    assert a.walls_m.tolist() == PLAN_A.walls_m.tolist() and b.walls_m.tolist() == PLAN_B.walls_m.tolist()  # no padding


def test_bad_plan_index_refused():
    env = hand_env()
    with pytest.raises(ValueError, match="scenario 1 asks for plan 5"):
        start(env, [[[20.0, 20.0], [480.0, 480.0]]] * 2, plans=(0, 5))
    fixed = UAVNavigationEnv(num_envs=2, num_uavs=2, seed=0)
    with pytest.raises(ValueError, match="plan_index"):
        fixed.reset(TensorDict({"plan_index": torch.tensor([0, 1])}, [2]))


def test_partial_reset_redraws_only_the_reset_scenarios_plans():
    env = UAVNavigationEnv(num_envs=6, num_uavs=4, floorplan="generated", plan_pool_size=4, seed=1, observation="map")
    td = env.reset()
    mask = torch.tensor([True, False, True, False, True, False])
    changed = torch.zeros(6, dtype=torch.bool)
    for _ in range(6):
        before = td["plan_index"].clone()
        td["_reset"] = mask[:, None]
        td = env.reset(td, select_reset_only=True)  # as TorchRL's automatic resets call it
        assert torch.equal(env.plan_index, td["plan_index"])  # the env's own state, not only TorchRL's merge
        assert torch.equal(td["plan_index"][~mask], before[~mask])
        changed |= td["plan_index"] != before
        for b in range(6):  # each scenario's walls and map are its plan's
            p = int(td["plan_index"][b])
            assert torch.equal(env.walls_m[b].nan_to_num(-1.0), env.pool.walls_m[p].nan_to_num(-1.0))
            assert torch.equal(td["observation"][b, 0], env.pool.wall_map[p])
    assert changed[mask].all() and not changed[~mask].any()


def test_same_seed_same_plans_other_seed_other_plans():
    make = lambda seed: UAVNavigationEnv(num_envs=3, num_uavs=2, floorplan="generated", plan_pool_size=2, seed=seed)  # noqa: E731
    a, b, c = make(3), make(3), make(4)
    assert torch.equal(a.pool.walls_m.nan_to_num(-1), b.pool.walls_m.nan_to_num(-1))
    assert torch.equal(a.reset()["plan_index"], b.reset()["plan_index"])
    assert a.pool.walls_m.shape != c.pool.walls_m.shape or not torch.equal(
        a.pool.walls_m.nan_to_num(-1), c.pool.walls_m.nan_to_num(-1)
    )
    # the pool is the generator's plans for the seeds pool_seeds(seed, size)
    assert torch.equal(a.pool.plan(1).walls_m, generate_floorplan(pool_seeds(3, 2)[1]).walls_m)


def test_fixed_plans_keep_their_shapes():
    env = UAVNavigationEnv(num_envs=2, num_uavs=2, seed=0)
    assert env.walls_m.shape == (10, 4) and "plan_index" not in env.reset().keys()


def test_check_env_specs_generated():
    for observation in ("rss", "map"):
        env = UAVNavigationEnv(num_envs=2, num_uavs=3, floorplan="generated", plan_pool_size=2, seed=0,
                               observation=observation)
        check_env_specs(env)


def test_uniform_legal_moves_never_crash_on_generated_plans():
    env = UAVNavigationEnv(num_envs=4, num_uavs=8, floorplan="generated", plan_pool_size=4, seed=2, start="random")
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    crashes = 0
    for _ in range(150):
        mask = td["agents", "action_mask"]
        td["agents", "action"] = torch.multinomial(mask.reshape(-1, mask.shape[-1]).float(), 1, generator=gen).reshape(4, 8)
        td = env.step(td)["next"]
        crashes += int(td["agents", "crashed"].sum())
    assert crashes == 0
    assert len(set(td["plan_index"].tolist())) > 1  # the scenarios really were on different plans


def test_batched_walls_with_nan_padding_against_hand_geometry():
    gen = torch.Generator().manual_seed(0)
    counts = [3, 0, 5]
    walls = torch.full((3, 5, 4), float("nan"))
    for b, n in enumerate(counts):
        walls[b, :n] = torch.rand(n, 4, generator=gen) * 100
    start_m = torch.rand(3, 40, 2, generator=gen) * 100
    end_m = start_m + (torch.rand(3, 40, 2, generator=gen) - 0.5) * 60
    hit = crosses_walls(start_m, end_m, walls)
    for b, n in enumerate(counts):
        expected = _touches(start_m[b].double().numpy(), end_m[b].double().numpy(), walls[b, :n].double().numpy())
        assert hit[b].tolist() == expected.tolist()


@pytest.mark.parametrize("name", ["greedy", "lloyd", "frontier", "evolutionary", "milp"])
def test_baselines_never_crash_on_generated_plans(name):
    env = UAVNavigationEnv(num_envs=3, num_uavs=4, floorplan="generated", plan_pool_size=3, seed=5, episode_steps=30)
    options = {"evolutionary": {"population": 8, "generations": 3}, "milp": {"time_limit_s": 2.0, "link_draws": 1}}.get(name, {})
    rollout = env.rollout(30, make_baseline(name, env, **options))
    assert not rollout["next", "agents", "crashed"].any()
    if name != "greedy":  # (SINR ascent may rightly stay near the base stations)
        assert (rollout["next", "agents", "distance_m"][:, -1].sum(-1) > 0).all()  # they did fly


def test_near_wall_shortcut_matches_all_walls():
    """Motion and masks on generated plans test only the walls near each UAV's zone: same answers
    as the move against every wall of the scenario's plan, on random and wall-hugging positions."""
    from uav_torchrl.world import legal_moves, move_uavs

    env = UAVNavigationEnv(num_envs=8, num_uavs=16, floorplan="generated", plan_pool_size=4, seed=3)
    env.reset()
    gen = torch.Generator().manual_seed(1)
    c = env.config
    for _ in range(5):
        position = torch.rand(8, 16, 2, generator=gen) * 500.0
        # half the UAVs within 3 m of a wall end or point, where the shortcut could go wrong
        walls = env.walls_m
        pick = torch.randint(0, walls.shape[1], (8, 16), generator=gen)
        w = walls[torch.arange(8)[:, None], pick]  # [8, 16, 4]
        t = torch.rand(8, 16, 1, generator=gen)
        on_wall = w[..., :2] + t * (w[..., 2:] - w[..., :2]) + (torch.rand(8, 16, 2, generator=gen) - 0.5) * 6.0
        usable = ~torch.isnan(on_wall).any(-1) & (torch.arange(16) % 2 == 0)
        position = torch.where(usable[..., None], on_wall.clamp(0.0, 500.0), position)
        action = torch.randint(0, c.num_actions, (8, 16), generator=gen)
        fast = env._move(position, action)
        full = move_uavs(position, action, env.directions, c.step_length_m, env.walls_m, c.area_m)
        for a, b in zip(fast, full):
            assert torch.equal(a, b)
        mask = env._mask(position)["agents/action_mask"]
        assert torch.equal(mask, legal_moves(position, env.directions, c.step_length_m, env.walls_m, c.area_m))


def test_local_view_walls_are_each_scenarios_plan(tmp_path):
    """The egocentric views' wall channels of a scenario equal those of a fixed-plan env on its plan."""
    from uav_torchrl.world.generate import write_floorplan_yaml

    env = hand_env(observation="local")
    positions = [[[248.5, 200.0], [200.0, 248.5]]] * 2
    td = start(env, positions)
    walls = {}
    for b, plan in enumerate((PLAN_A, PLAN_B)):
        path = write_floorplan_yaml(plan, tmp_path / f"{plan.name}.yaml")
        fixed = UAVNavigationEnv(num_envs=1, num_uavs=2, seed=0, floorplan=str(path), observation="local")
        ref = fixed.reset(TensorDict({"agents": TensorDict({"position_m": torch.tensor(positions[:1])}, [1, 2])}, [1]))
        for key in ("view", "view_coarse"):
            assert torch.equal(td["agents", key][b, :, 0], ref["agents", key][0, :, 0]), (plan.name, key)
        walls[b] = td["agents", "view"][b, :, 0]
    assert not torch.equal(walls[0], walls[1])


def test_config_checks_for_generated_plans():
    with pytest.raises(ValueError, match="grid_size"):
        UAVNavigationEnv(floorplan="generated", grid_size=4)
    with pytest.raises(ValueError, match="plan_pool_size"):
        UAVNavigationEnv(floorplan="generated", plan_pool_size=0)
    with pytest.raises(ValueError, match="'generated'"):
        UAVNavigationEnv(floorplan="no_such_plan")


def test_set_seed_keeps_the_pool_and_plan_pool_seed_picks_it():
    env = UAVNavigationEnv(num_envs=3, num_uavs=2, floorplan="generated", plan_pool_size=2, seed=3)
    td = env.reset()
    walls, plans = env.walls_m.clone(), td["plan_index"].clone()
    env.set_seed(11)  # as a collector does mid-run: the running episodes keep their plans and walls
    assert torch.equal(env.walls_m.nan_to_num(-1), walls.nan_to_num(-1)) and torch.equal(env.plan_index, plans)
    a = UAVNavigationEnv(num_envs=3, num_uavs=2, floorplan="generated", plan_pool_size=2, seed=1, plan_pool_seed=3)
    assert torch.equal(a.pool.walls_m.nan_to_num(-1), env.pool.walls_m.nan_to_num(-1))  # pool from plan_pool_seed
    held_out = UAVNavigationEnv(num_envs=3, num_uavs=2, floorplan="generated", plan_pool_size=2, seed=3, plan_pool_seed=99)
    assert set(held_out.pool.seeds).isdisjoint(env.pool.seeds)
    with pytest.raises(ValueError, match="plan_pool_seed"):
        UAVNavigationEnv(floorplan="generated", plan_pool_seed=1.5)

"""The flight-aware upper bound and the MILP planner, against brute force in the real env and geometry.

Tiny halls (6 x 6 zones of 10 m, 1-2 UAVs, 5 m moves, 4-7 steps, with and without a wall): the true
optimum is found by trying every action sequence in the env (K = 1: all 5^T sequences as one batch
of scenarios; K = 2: a dynamic programme over the joint positions with the env's own motion and
coverage functions, exact because the score is a sum over slots). Links always hold there
(threshold -300 dB), so the optimum is the geometric one the bound relaxes.
"""

import itertools
import time
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from uav_torchrl.baselines import flight_upper_bound, make_baseline, zone_graph
from uav_torchrl.baselines.common import navigate
from uav_torchrl.baselines.flight_bound import (
    block_nodes,
    build_flight_lp,
    default_block,
    max_zones_in_disk,
    solve_flight_bound,
    zone_distance_lower_bound_m,
)
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.evaluation import run_episode
from uav_torchrl.world import action_directions, covered_zones, move_uavs

WALL_YAML = "name: tiny_wall\narea_m: 60\nwalls:\n  - [30, 0, 30, 40]\n"


def tiny(floorplan: str, k: int, steps: int) -> UAVEnvConfig:
    return UAVEnvConfig.paper(
        area_m=60.0, grid_size=6, floorplan=floorplan, num_uavs=k, num_antennas=4, speed_kmh=18.0,
        episode_steps=steps, coverage_range_m=12.0, sinr_threshold_db=-300.0, start_jitter_m=2.0,
    )


@pytest.fixture(scope="module")
def wall_plan(tmp_path_factory):
    path = tmp_path_factory.mktemp("plans") / "tiny_wall.yaml"
    path.write_text(WALL_YAML)
    return str(path)


def start_of(config: UAVEnvConfig, seed: int) -> torch.Tensor:
    env = UAVNavigationEnv(config, num_envs=1, seed=seed)
    return env.reset()["agents", "position_m"][0]


def enumerate_single(config: UAVEnvConfig, start: torch.Tensor) -> float:
    """K = 1: every one of the 5^T action sequences, as 5^T scenarios of the real env from ``start``."""
    t = config.episode_steps
    seqs = torch.tensor(list(itertools.product(range(config.num_actions), repeat=t)))  # [5^T, T]
    env = UAVNavigationEnv(config, num_envs=seqs.shape[0], seed=0)
    env.simulate_reset()
    env._state["position_m"] = start[None].expand(seqs.shape[0], -1, -1).clone()
    for i in range(t):
        out = env.simulate_step(seqs[:, i : i + 1])
    return float(out["coverage_score"].max())


def dynamic_programme(config: UAVEnvConfig, start: torch.Tensor) -> float:
    """Exact optimum of sum over slots of |covered zones| / (T M), over all joint action sequences."""
    env = UAVNavigationEnv(config, num_envs=1, seed=0)
    k, a = config.num_uavs, config.num_actions
    joint = torch.tensor(list(itertools.product(range(a), repeat=k)))  # [A^K, K]
    directions = action_directions(a)
    pos, value = start[None], torch.zeros(1)
    for _ in range(config.episode_steps):
        n = pos.shape[0]
        p = pos[:, None].expand(n, joint.shape[0], k, 2).reshape(-1, k, 2)
        act = joint[None].expand(n, -1, -1).reshape(-1, k)
        new, _, _ = move_uavs(p, act, directions, config.step_length_m, env.walls_m, config.area_m)
        covered, _ = covered_zones(new, torch.ones(new.shape[:2], dtype=torch.bool), env.coverage, share=False)
        val = value[:, None].expand(n, joint.shape[0]).reshape(-1) + covered.sum(-1)
        key = torch.round(new.reshape(new.shape[0], -1) * 1e4).long()  # merge equal joint positions
        uniq, inv = torch.unique(key, dim=0, return_inverse=True)
        best = torch.full((uniq.shape[0],), -1.0).scatter_reduce(0, inv, val, "amax")
        first = torch.full((uniq.shape[0],), new.shape[0], dtype=torch.long).scatter_reduce(
            0, inv, torch.arange(new.shape[0]), "amin")
        pos, value = new[first], best
    return float(value.max()) / (config.episode_steps * config.num_zones)


CASES = [("open", 1, 7), ("wall", 1, 7), ("open", 2, 5), ("wall", 2, 5), ("wall", 2, 4)]


@pytest.fixture(scope="module")
def optima(wall_plan):
    out = {}
    for plan, k, steps in CASES:
        cfg = tiny(wall_plan if plan == "wall" else "open", k, steps)
        start = start_of(cfg, seed=3)
        opt = enumerate_single(cfg, start) if k == 1 else dynamic_programme(cfg, start)
        out[(plan, k, steps)] = (cfg, start, opt)
    return out


def test_dynamic_programme_matches_enumeration(optima):
    cfg, start, opt = optima[("wall", 1, 7)]
    assert dynamic_programme(cfg, start) == pytest.approx(opt, abs=1e-6)


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("coarse_slots", [1, 3])
def test_bound_is_above_the_true_optimum(optima, case, coarse_slots):
    cfg, _, opt = optima[case]
    assert opt > 0.1  # not trivial: the UAVs cover several zones of the 36 in most slots
    bound = flight_upper_bound(cfg, coarse_slots=coarse_slots, cache_dir=None)
    assert opt <= bound + 1e-9
    assert bound <= 1.0


@pytest.mark.parametrize("case", CASES)
def test_block_bound_is_a_looser_bound(optima, case):
    """Masses on block x block squares of zones (block 2, 3 on the 6 x 6 halls): still above the true
    optimum, and at least the zone LP's optimum (a relaxation of it; both LPs solved exactly)."""
    cfg, _, opt = optima[case]
    exact = flight_upper_bound(cfg, coarse_slots=3, block=1, method="highs", cache_dir=None)
    for block in (2, 3):
        looser = flight_upper_bound(cfg, coarse_slots=3, block=block, method="highs", cache_dir=None)
        assert opt <= exact + 1e-9 <= looser + 2e-9


def test_block_nodes_by_hand():
    """A 4 x 4 grid of zones 0..15 (row-major) in 2 x 2 squares: squares {0,1,4,5}, {2,3,6,7}, ..."""
    zones = torch.arange(16).numpy()
    assert block_nodes(zones, 4, 2, np.min, 1).tolist() == [0, 2, 8, 10]
    assert block_nodes(zones, 4, 2, np.max, 1).tolist() == [5, 7, 13, 15]
    pair = zones[:, None] * 100 + zones[None, :]  # [16, 16]: the least over square A x square B
    assert block_nodes(pair, 4, 2, np.min, 2)[1, 2].item() == 2 * 100 + 8
    assert block_nodes(pair, 4, 2, np.min, 2).shape == (4, 4)


def test_default_block_by_hand():
    """2 where a coarse step flies more than two zones (2 x 15.625 = 31.25 m): env=small, 5 slots of
    10 m = 50 m; env=paper, 5 slots of 2.78 m = 13.9 m, 11 slots 30.6 m, 12 slots 33.3 m; an odd grid keeps 1."""
    assert default_block(_preset("small"), 5) == 2
    assert default_block(_preset("paper"), 5) == 1 and default_block(_preset("paper"), 11) == 1
    assert default_block(_preset("paper"), 12) == 2
    assert default_block(_preset("small").replace(grid_size=31), 5) == 1
    with pytest.raises(ValueError, match="block=3: must be an integer >= 1 dividing grid_size=32"):
        build_flight_lp(_preset("small"), 5, block=3)


def test_bound_knows_the_flight():
    # paper preset, 30 slots: a UAV flies at most 30 * 2.78 = 83.3 m. The LP's reach is generous by
    # two zone squares (the start zone, holding the corner, and the zone reached: a diagonal of 22.1 m
    # each) and by the flight e <= 3 moves of the slots a coarse time stands for, so no zone whose
    # centre lies farther than 83.3 + 2 * 22.1 + 8.3 + R_c from both corners can count:
    cfg = UAVEnvConfig.paper(episode_steps=30)
    bound = flight_upper_bound(cfg, cache_dir=None)
    radius_m = 83.34 + 2 * cfg.zone_m * math.sqrt(2) + 3 * cfg.step_length_m + cfg.coverage_range_m
    centres = zone_graph(cfg).centres_m
    near = (torch.linalg.vector_norm(centres, dim=-1) <= radius_m) | (
        torch.linalg.vector_norm(centres - cfg.area_m, dim=-1) <= radius_m)
    assert bound <= float(near.float().mean())  # ~0.2, where a static placement of 32 UAVs covers ~0.75
    assert bound < 0.25


@pytest.mark.parametrize("case", CASES)
def test_milp_planner_reaches_90_percent_of_the_optimum(optima, case):
    cfg, start, opt = optima[case]
    env = UAVNavigationEnv(cfg, num_envs=1, seed=3)
    policy = make_baseline("milp", env, time_limit_s=20, points="half", stride=1, link_draws=0)
    score = float(run_episode(policy, env)["coverage_score"][0])
    assert score >= 0.9 * opt


def test_max_zones_in_disk_hand_values():
    # radius 1/2: two neighbours; 1/sqrt 2: a unit square's 4 corners; 1: a point and its 4
    # neighbours; sqrt 2: a 3 x 3 block; radius 3: 32 (centre at a cell centre), not the 29 of a lattice point
    assert [max_zones_in_disk(r) for r in (0.4, 0.5, 1 / math.sqrt(2), 1.0, math.sqrt(2), 3.0)] == [1, 2, 4, 5, 9, 32]


def test_distance_lower_bound_geometry():
    # open hall with 5 axis moves: the Manhattan gap between the closed squares
    cfg = UAVEnvConfig.paper(floorplan="open", grid_size=8)
    lb = zone_distance_lower_bound_m(cfg)
    z = cfg.zone_m
    assert float(lb[0, 63]) == pytest.approx(12 * z)  # (0,0) -> (7,7): 6 + 6 zone widths
    assert float(lb[0, 9]) == 0.0  # diagonal neighbours touch at a corner
    # paper hall: zones (row 0, col 15) and (row 0, col 16) lie either side of the wall x = 250, whose
    # doorway begins at y = 109.375: the shortest path between the squares is 2 x 93.75 m
    lb = zone_distance_lower_bound_m(UAVEnvConfig.paper())
    assert 150.0 < float(lb[15, 16]) <= 187.5 + 1e-6


def test_distance_lower_bound_holds_along_real_flights():
    # UAVs flying shortest paths (through the doorways) to random targets in the paper hall: between
    # any two slots s < t, the bound between their zones never exceeds the (t - s) moves flown
    cfg = UAVEnvConfig.paper(num_uavs=8, episode_steps=120)
    env = UAVNavigationEnv(cfg, num_envs=8, seed=1)
    graph = zone_graph(cfg)
    pos = env.reset()["agents", "position_m"]
    targets = torch.randint(0, cfg.num_zones, pos.shape[:2], generator=torch.Generator().manual_seed(0))
    zones = [graph.zone_index(pos)]
    for _ in range(cfg.episode_steps):
        pos, _, _ = move_uavs(pos, navigate(pos, targets, graph, cfg), env.directions, cfg.step_length_m,
                              env.walls_m, cfg.area_m)
        zones.append(graph.zone_index(pos))
    z = torch.stack(zones)  # [T + 1, B, K]
    lb = zone_distance_lower_bound_m(cfg)
    t = torch.arange(z.shape[0], dtype=torch.float64)
    gap = lb[z[:, None], z[None, :]]  # [T + 1, T + 1, B, K]
    allowed = (t[None, :] - t[:, None]).abs()[..., None, None] * cfg.step_length_m
    assert bool((gap <= allowed + 1e-6).all())
    assert float(gap.max()) > 250.0  # the flights went far (120 moves: at most 333 m)


def test_bound_is_cached_and_a_solve_says_so_first(tmp_path, optima, capfd):
    """A solve prints one line first (its size, an estimate, the option that skips it), then a line per
    temperature of the Lagrangian; the cached second call prints nothing."""
    cfg = optima[("open", 2, 5)][0]
    first = solve_flight_bound(cfg, coarse_slots=2, cache_dir=tmp_path)
    said = capfd.readouterr().out.splitlines()
    again = solve_flight_bound(cfg, coarse_slots=2, cache_dir=tmp_path)
    assert not first["cached"] and again["cached"] and again["bound"] == first["bound"]
    assert len(list(tmp_path.glob("*.json"))) == 1
    assert said[0].startswith("flight-aware bound: solving an LP of ") and "flight_bound=false skips it" in said[0]
    assert f"{first['sizes']['variables']:,} variables" in said[0]
    assert any("temperature" in line for line in said[1:])  # the solver's progress
    assert capfd.readouterr().out == ""



def test_two_callers_of_one_bound_solve_it_once(tmp_path, optima, monkeypatch):
    """Two callers that need the same uncached bound at once (make -j2 figures): the second waits
    for the first's solve (a lock per cache entry) and reads its result; the LP is solved once."""
    import threading

    import uav_torchrl.baselines.flight_bound as fb

    solves, solve = [], fb._solve

    def slow_solve(*args):
        solves.append(args)
        time.sleep(0.5)  # the other caller arrives while this one solves
        return solve(*args)

    monkeypatch.setattr(fb, "_solve", slow_solve)
    monkeypatch.setattr(fb, "_MEMORY", {})
    cfg = optima[("open", 2, 5)][0]
    results = [None, None]

    def call(i):
        results[i] = solve_flight_bound(cfg, coarse_slots=2, cache_dir=tmp_path, verbose=False)

    threads = [threading.Thread(target=call, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
        time.sleep(0.1)
    for t in threads:
        t.join()
    assert len(solves) == 1
    assert [r["cached"] for r in results] == [False, True] and results[0]["bound"] == results[1]["bound"]


def _preset(name: str) -> UAVEnvConfig:
    """The env config recipes/evaluate.py builds for env=<name> (paper values, then the preset's fields)."""
    import yaml

    fields = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs" / "env" / f"{name}.yaml").read_text()) or {}
    return UAVEnvConfig.paper(**fields)


@pytest.mark.parametrize("preset", ["paper", "ec3", "small"])
def test_every_preset_bound_is_shipped(preset, tmp_path):
    """The bound of each built-in preset (default coverage range) is shipped, keyed by its config
    hash: solve_flight_bound finds it without solving (no cache folder, under a second); a
    changed config hashes to a key that is not shipped."""
    from uav_torchrl.baselines.flight_bound import bound_cache_key, shipped_bounds

    config = _preset(preset)
    shipped = shipped_bounds()
    key = bound_cache_key(config, 5)
    assert key in shipped and shipped[key]["preset"] == preset
    start = time.perf_counter()
    result = solve_flight_bound(config, cache_dir=tmp_path)
    assert time.perf_counter() - start < 1.0 and result["cached"] and result["bound"] == shipped[key]["bound"]
    assert 0 < result["bound"] <= 1 and not list(tmp_path.iterdir())
    changed = config.replace(coverage_range_m=config.coverage_range_m + 1.0)
    assert bound_cache_key(changed, 5) not in shipped and bound_cache_key(config, 4) not in shipped


def _tiny_lp():
    """min -x1 - x2 s.t. x1 + 2 x2 <= 4, 3 x1 + x2 <= 6, x1 - x2 = 0.4, 0 <= x <= 10. By hand: x1 = 1.6,
    x2 = 1.2 (the two inequalities meet there and x1 - x2 = 0.4 holds), optimum -2.8."""
    import scipy.sparse as sp

    a = sp.csr_matrix(np.array([[1.0, 2.0], [3.0, 1.0], [1.0, -1.0]]))
    lo, hi = np.array([-np.inf, -np.inf, 0.4]), np.array([4.0, 6.0, 0.4])
    return np.array([-1.0, -1.0]), a, lo, hi, np.zeros(2), np.full(2, 10.0)


def test_certified_bound_of_the_exact_dual_is_the_optimum():
    """At the optimum the rows 1 and 2 are tight; one dual: y = (-0.4, -0.2, 0) solves -1 = y1 + 3 y2,
    -1 = 2 y1 + y2, and its dual objective 4 y1 + 6 y2 = -2.8 is the optimum."""
    from uav_torchrl.baselines.flight_bound import certified_lower_bound

    c, a, lo, hi, cl, cu = _tiny_lp()
    assert certified_lower_bound(c, a, lo, hi, cl, cu, np.array([-0.4, -0.2, 0.0])) == pytest.approx(-2.8, abs=1e-8)
    assert certified_lower_bound(c, a, lo, hi, cl, cu, np.array([-0.4, -0.2, 0.0])) <= -2.8


def test_certified_bound_of_any_dual_is_below_the_optimum():
    """Perturbed, wrong-signed, zero or huge duals: the value is a lower bound on the minimum (-2.8)
    every time, and strictly below it away from an optimal dual."""
    from uav_torchrl.baselines.flight_bound import certified_lower_bound

    c, a, lo, hi, cl, cu = _tiny_lp()
    rng = np.random.default_rng(0)
    values = [certified_lower_bound(c, a, lo, hi, cl, cu, np.array([-0.4, -0.2, 0.0]) + rng.normal(0, s, 3))
              for s in (1e-3, 0.1, 1.0, 100.0) for _ in range(50)]
    values += [certified_lower_bound(c, a, lo, hi, cl, cu, y) for y in (np.zeros(3), np.array([5.0, 5.0, 5.0]))]
    assert max(values) <= -2.8 + 1e-12
    assert certified_lower_bound(c, a, lo, hi, cl, cu, np.zeros(3)) == pytest.approx(-20.0)  # boxes only
    assert min(values) < -2.9


def test_lagrangian_bound_is_above_the_true_optimum_and_near_the_exact_lp(optima):
    """The Lagrangian bound: with no multipliers it is the trivial bound (every coverable zone in every
    slot), from the one-disk start it is at most K c_max / M, after lagrangian_solve within 2e-3 of
    SciPy's exact LP optimum and, like it, above the brute-force optimum; random multipliers give
    values above the LP optimum too (weak duality)."""
    from uav_torchrl.baselines.flight_bound import lagrangian_bound, lagrangian_solve, solve_lp_exact

    rng = np.random.default_rng(0)
    for case in CASES:
        cfg, _, opt = optima[case]
        lp = build_flight_lp(cfg, 3)
        exact = solve_lp_exact(lp)
        got, v = lagrangian_solve(lp, time_limit_s=60.0)
        assert opt <= exact + 1e-9 <= got + 2e-9 and got <= exact + 2e-3
        trivial = float(lp.bounds[len(lp.c) - len(lp.y_time):, 1].sum()) * lp.scale
        assert lagrangian_bound(lp, np.zeros_like(v)) == pytest.approx(min(1.0, trivial))
        disk = np.zeros_like(v)
        disk[lp.flow["disk_rows"]] = 1.0
        assert lagrangian_bound(lp, disk) <= cfg.num_uavs * max_zones_in_disk(cfg.coverage_range_m / cfg.zone_m) / cfg.num_zones + 1e-9
        for scale in (0.01, 0.3, 3.0):
            assert lagrangian_bound(lp, v + rng.normal(0, scale, v.shape)) >= exact - 1e-9


def test_shipped_paper_bounds_cover_every_range_and_every_measured_episode():
    """The paper preset's bound is shipped at each of fig2a's 7 ranges, rises with the range, stays
    below K c_max / M (what K disks could cover in every slot) and above every episode of every method
    that the shipped Fig. 2(a) CSV records (real episodes of the env, per seed)."""
    import csv

    from uav_torchrl.baselines.flight_bound import bound_cache_key, shipped_bounds

    paper = _preset("paper")
    ranges = [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
    bounds = []
    for r in ranges:
        key = bound_cache_key(paper.replace(coverage_range_m=r * paper.zone_m), 5)
        assert key in shipped_bounds(), f"R_c = {r} zone widths not shipped"
        bounds.append(shipped_bounds()[key]["bound"])
        assert bounds[-1] <= paper.num_uavs * max_zones_in_disk(r) / paper.num_zones + 1e-9
    assert all(a < b for a, b in zip(bounds, bounds[1:]))
    rows = list(csv.DictReader((Path(__file__).resolve().parents[1] / "docs" / "figures"
                                / "fig2a_coverage_vs_range.csv").open()))
    episodes = 0
    for row in rows:
        if row["method"] in ("flight_bound", "upper_bound"):
            continue
        bound = bounds[ranges.index(float(row["range_zones"]))]
        for value in row["per_seed"].split(";"):
            assert float(value) <= bound, (row["method"], row["range_zones"], value, bound)
            episodes += 1
    assert episodes >= 7 * 9 * 3  # 9 methods x 7 ranges x 3 replicates


def test_slice_cuts_keep_the_bound_above_the_true_optimum(optima):
    """recipes/bound_gap.py's per-coarse-time cover cuts (a measured direction, docs/evaluation.md):
    with them the bound is no larger than without, and still above the brute-force optimum."""
    import importlib.util

    from uav_torchrl.baselines.flight_bound import lagrangian_solve

    spec = importlib.util.spec_from_file_location("bound_gap", Path(__file__).resolve().parents[1] / "recipes" / "bound_gap.py")
    gap = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gap)
    for case in CASES:
        cfg, _, opt = optima[case]
        lp = build_flight_lp(cfg, 5)
        plain = flight_upper_bound(cfg, coarse_slots=5, method="highs", cache_dir=None)
        cut, caps = gap.with_slice_cuts(lp, cfg, 2)
        assert ((0 <= caps) & (caps <= 1 + 1e-9)).all()
        start = np.zeros(cut.a_ub.shape[0])
        start[lp.flow["disk_rows"]] = 1.0
        tighter, _ = lagrangian_solve(cut, start, time_limit_s=60.0)
        assert opt <= tighter + 1e-9 and tighter <= plain + 2e-3

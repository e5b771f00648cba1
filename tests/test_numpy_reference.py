"""The naive numpy env (the benchmark baseline) and the batched torch env simulate the same physics.

Deterministic quantities (path loss, association, power split, moves, coverage sets) must agree
on the same positions, and match hand-computed values; random ones (fading, precoded powers)
must agree in distribution, and the MRT signal power must average p * Nt * beta (design section 2).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from uav_torchrl import physics
from uav_torchrl.bench import NumpyUAVEnv
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.world import action_directions, covered_zones, move_uavs


def make_pair(**overrides):
    cfg = UAVEnvConfig.paper(**overrides)
    return NumpyUAVEnv(cfg, seed=1), UAVNavigationEnv(cfg, num_envs=1, seed=2), cfg


def to_torch(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(x, dtype=torch.float32)


# Five hand-placed UAVs: three nearer BS 0 at (0, 0), two nearer BS 1 at (500, 500).
POSITIONS_M = np.array([[0.0, 0.0], [100.0, 50.0], [50.0, 60.0], [400.0, 480.0], [300.0, 240.0]])


def test_pathloss_association_and_power_split_agree_with_torch_and_by_hand():
    np_env, env, cfg = make_pair(num_uavs=5, floorplan="open")
    distance_m, angle_rad = np_env.geometry(POSITIONS_M)
    gain = np_env.large_scale_gain(distance_m)
    t_dist, t_angle = physics.bs_geometry(
        to_torch(POSITIONS_M), env.bs_xy_m, env.broadside_rad, cfg.uav_altitude_m, cfg.bs_height_m
    )
    t_gain = physics.large_scale_gain(t_dist, cfg.carrier_hz, cfg.pathloss_exponent)
    np.testing.assert_allclose(distance_m, t_dist.numpy(), rtol=1e-6)
    np.testing.assert_allclose(angle_rad, t_angle.numpy(), atol=1e-5)
    np.testing.assert_allclose(gain, t_gain.numpy(), rtol=1e-4)
    # by hand: the UAV above BS 0 is 10 m away (20 m altitude, 10 m mast), on the array's broadside - 45 deg
    wavelength = 299_792_458.0 / 2.4e9
    pl_db = 20 * math.log10(4 * math.pi / wavelength) + 38.0 * math.log10(10.0)
    assert distance_m[0, 0] == pytest.approx(10.0)
    assert 10 * math.log10(1 / gain[0, 0]) == pytest.approx(pl_db, abs=1e-9)
    assert pl_db == pytest.approx(78.05, abs=0.01)
    link = np_env.links(POSITIONS_M)
    np.testing.assert_array_equal(link["serving"], [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(physics.association(t_gain).numpy(), [0, 0, 0, 1, 1])
    expected_power = [20 / 3, 20 / 3, 20 / 3, 10.0, 10.0]
    np.testing.assert_allclose(link["power_w"], expected_power)
    t_power = physics.power_allocation_w(physics.association(t_gain), cfg.tx_power_w)
    np.testing.assert_allclose(t_power.numpy(), expected_power, rtol=1e-6)


def test_moves_and_wall_checks_agree():
    np_env, env, cfg = make_pair(num_uavs=4)  # paper_hall: a wall on x = 250 for y in [0, 109.375]
    position = np.array([[248.0, 50.0], [1.0, 1.0], [60.0, 300.0], [100.0, 100.0]])
    action = np.array([2, 4, 1, 0])  # east into the wall, west out of the hall, north, hover
    new, crashed, flown = np_env.move(position, action)
    t_new, t_crashed, t_flown = move_uavs(
        to_torch(position), torch.as_tensor(action), action_directions(5), cfg.step_length_m, env.walls_m, cfg.area_m
    )
    step = 10 / 3.6
    np.testing.assert_allclose(new, [[248.0, 50.0], [1.0, 1.0], [60.0, 300.0 + step], [100.0, 100.0]])
    np.testing.assert_array_equal(crashed, [True, True, False, False])
    np.testing.assert_allclose(flown, [0.0, 0.0, step, 0.0])
    np.testing.assert_allclose(t_new.numpy(), new, rtol=1e-6)
    np.testing.assert_array_equal(t_crashed.numpy(), crashed)
    np.testing.assert_allclose(t_flown.numpy(), flown, rtol=1e-6)


def torch_coverage(env: UAVNavigationEnv, position_m: np.ndarray, link_ok: np.ndarray):
    covered, share = covered_zones(to_torch(position_m)[None], torch.as_tensor(link_ok)[None], env.coverage)
    return covered[0].numpy(), share[0].numpy()


@pytest.mark.parametrize("los_all_zones", [False, True])
def test_coverage_matches_torch_on_open_plan_anywhere(los_all_zones):
    cfg = UAVEnvConfig.paper(num_uavs=8, floorplan="open")
    np_env, env = NumpyUAVEnv(cfg, seed=0, los_all_zones=los_all_zones), UAVNavigationEnv(cfg, seed=0)
    rng = np.random.default_rng(3)
    for _ in range(30):
        # float32-representable positions so both envs see the very same points
        position = rng.uniform(0, cfg.area_m, (8, 2)).astype(np.float32).astype(np.float64)
        link_ok = rng.random(8) < 0.8
        covered, share = np_env.coverage(position, link_ok)
        t_covered, t_share = torch_coverage(env, position, link_ok)
        np.testing.assert_array_equal(covered, t_covered)
        np.testing.assert_allclose(share, t_share, rtol=1e-6)
    # by hand: at a zone centre, R_c = 3 zones covers the 29 zones with di^2 + dj^2 <= 9
    centre = np.array([[(10 + 0.5) * cfg.zone_m, (20 + 0.5) * cfg.zone_m]])
    one = NumpyUAVEnv(cfg.replace(num_uavs=1), los_all_zones=los_all_zones)
    covered, share = one.coverage(centre, np.array([True]))
    assert covered.sum() == 29 and share[0] == 29
    assert one.coverage(centre, np.array([False]))[0].sum() == 0
    # two UAVs on the same spot split those 29 zones: 14.5 each
    two = NumpyUAVEnv(cfg.replace(num_uavs=2), los_all_zones=los_all_zones)
    covered, share = two.coverage(np.repeat(centre, 2, 0), np.array([True, True]))
    assert covered.sum() == 29 and np.all(share == 14.5)


@pytest.mark.parametrize("los_all_zones", [False, True])
def test_coverage_matches_torch_on_paper_hall_at_zone_centres(los_all_zones):
    cfg = UAVEnvConfig.paper(num_uavs=12)
    np_env, env = NumpyUAVEnv(cfg, seed=0, los_all_zones=los_all_zones), UAVNavigationEnv(cfg, seed=0)
    rng = np.random.default_rng(4)
    for _ in range(30):
        cells = rng.integers(0, cfg.grid_size, (12, 2))
        position = (cells + 0.5) * cfg.zone_m
        link_ok = rng.random(12) < 0.8
        covered, share = np_env.coverage(position, link_ok)
        t_covered, t_share = torch_coverage(env, position, link_ok)
        np.testing.assert_array_equal(covered, t_covered)
        np.testing.assert_allclose(share, t_share, rtol=1e-6)
    # by hand: beside the wall x = 250 (y < 109.375) nothing east of it is covered: the 29-zone
    # disk loses its 5 + 5 + 1 zones one, two and three columns east
    one = NumpyUAVEnv(cfg.replace(num_uavs=1), los_all_zones=los_all_zones)
    position = np.array([[(15 + 0.5) * cfg.zone_m, (3 + 0.5) * cfg.zone_m]])
    covered, _ = one.coverage(position, np.array([True]))
    cols = np.flatnonzero(covered) % cfg.grid_size
    assert cols.max() == 15 and covered.sum() == 29 - 11
    single = UAVNavigationEnv(cfg.replace(num_uavs=1))
    np.testing.assert_array_equal(covered, torch_coverage(single, position, np.array([True]))[0])


def signal_samples(np_env, env, position_m, draws_np, batch_torch):
    """Received powers over many fading draws at fixed positions: numpy [N, K, K] and torch [B, K, K]."""
    np_r = np.stack([np_env.links(position_m)["received_w"] for _ in range(draws_np)])
    t_r = env.links(to_torch(position_m)[None].expand(batch_torch, -1, -1).contiguous())["received_w"].double().numpy()
    return np_r, t_r


def db(x):
    return 10 * math.log10(x)


@pytest.mark.parametrize("beamformer", ["mrt", "zf", "rzf"])
def test_precoded_powers_agree_in_distribution(beamformer):
    k = 16
    cfg = UAVEnvConfig.paper(num_uavs=k, floorplan="open", beamformer=beamformer)
    np_env, env = NumpyUAVEnv(cfg, seed=5), UAVNavigationEnv(cfg, num_envs=1, seed=6)
    position = np.random.default_rng(7).uniform(20, 480, (k, 2)).astype(np.float32).astype(np.float64)
    np_r, t_r = signal_samples(np_env, env, position, 600, 1500)  # interference is heavy-tailed
    link = np_env.links(position)
    scale = link["power_w"] * cfg.num_antennas * link["gain"][link["serving"], np.arange(k)]  # p * Nt * beta
    eye = np.eye(k, dtype=bool)
    np_signal = (np_r[:, eye] / scale).mean()  # averaged over draws and UAVs, in units of p Nt beta
    t_signal = (t_r[:, eye] / scale).mean()
    assert abs(db(np_signal) - db(t_signal)) < 0.3
    # the fading's shape, not only its mean: the signal's coefficient of variation per UAV depends on
    # the Rician factor and on how correlated the sub-paths are (their angular spread)
    cv = lambda r: (r[:, eye].std(0) / r[:, eye].mean(0)).mean()  # noqa: E731
    assert abs(cv(np_r) / cv(t_r) - 1) < 0.05, (cv(np_r), cv(t_r))
    np_interf, t_interf = np_r[:, ~eye].sum(-1).mean(), t_r[:, ~eye].sum(-1).mean()
    assert abs(db(np_interf) - db(t_interf)) < 0.3
    if beamformer == "mrt":  # E|h|^2 = Nt beta: MRT's signal averages p Nt beta
        assert abs(db(np_signal)) < 0.3 and abs(db(t_signal)) < 0.3
    if beamformer == "zf":  # the beams of one BS null each other's UAVs
        same_bs = link["serving"][:, None] == link["serving"][None, :]
        leak = np_r[:, same_bs & ~eye].max() / np_r[:, eye].min()
        assert leak < 1e-9


def test_episode_semantics():
    np_env = NumpyUAVEnv(UAVEnvConfig.paper(num_uavs=6, episode_steps=3), seed=0)
    first = np_env.reset()
    start = first["agents/position_m"]
    assert np.all(np.hypot(*start[:3].T) <= 5.0) and np.all(np.hypot(*(500 - start[3:]).T) <= 5.0)
    assert first["observation"].shape == (4, 6, 6) and np.all(first["observation"] == first["observation"][-1])
    previous = first
    for t in range(3):
        out = np_env.step(np.array([2, 2, 2, 4, 4, 4]))  # into the hall: east from (0, 0), west from (500, 500)
        np.testing.assert_array_equal(out["observation"][:3], previous["observation"][1:])  # history shifts
        sinr = 10 ** (out["agents/sinr_db"] / 10)
        np.testing.assert_allclose(out["agents/reward"], np.where(sinr > 1, sinr, -1.0))
        assert out["truncated"] == (t == 2)
        previous = out
    np.testing.assert_allclose(out["agents/distance_m"], 3 * 10 / 3.6)
    with pytest.raises(ValueError):
        np_env.step(np.full(6, 5))

"""UAVNavigationEnv: TorchRL contract, batching, seeding, resets, rewards, validation (HELPERS.md).

Expected values come from the documented formulas (reward, coverage score, Jain index, start
positions, the radio physics written out by hand), never from a second call of the same code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from conftest import MALFORMED_PLANS
from torchrl.envs.utils import check_env_specs

from uav_torchrl import physics
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv

SMALL = dict(num_envs=3, num_uavs=4, num_antennas=8, floorplan="open")  # "open": no per-env visibility table to build
NOISE_W = 10.0 ** ((-174.0 + 10.0 * math.log10(20e6) + 9.0 - 30.0) / 10.0)
STEP_M = 10.0 / 3.6  # 10 km/h for 1 s


def make_env(seed=0, **overrides):
    return UAVNavigationEnv(**{**SMALL, **overrides}, seed=seed)


def hand_beta(distance_m):
    lam = 299_792_458.0 / 2.4e9
    return 10.0 ** (-(20.0 * np.log10(4.0 * np.pi / lam) + 38.0 * np.log10(distance_m)) / 10.0)


def step_with(env, td, action):
    td = td.clone()
    td["agents", "action"] = action
    out = env.step(td)
    return out, out["next"]


def random_actions(env, steps, seed=0):
    g = torch.Generator().manual_seed(seed)
    c = env.config
    return torch.randint(0, c.num_actions, (steps, env.num_envs, c.num_uavs), generator=g)


def run(env, actions):
    """Reset, then step through a fixed action sequence: the list of "next" tensordicts."""
    td, outs = env.reset(), []
    for action in actions:
        _, td = step_with(env, td, action)
        outs.append(td)
    return outs


def assert_td_equal(a, b, index=None):
    for key in a.keys(True, True):
        x, y = a.get(key), b.get(key)
        if index is not None:
            x, y = x[index], y[index]
        assert torch.equal(x, y), key


# --------------------------------------------------------------------- TorchRL contract
@pytest.mark.parametrize("observation", ["rss", "map"])
@pytest.mark.parametrize("beamformer", ["mrt", "zf", "rzf"])
def test_check_env_specs(observation, beamformer):
    check_env_specs(make_env(observation=observation, beamformer=beamformer))


def test_check_env_specs_paper_hall_nine_actions():
    check_env_specs(make_env(floorplan="paper_hall", num_actions=9))


@pytest.mark.parametrize("observation", ["rss", "map"])
def test_output_shapes(observation):
    b, k, g = 3, 4, 32
    env = make_env(observation=observation)
    td = env.reset()
    _, nxt = step_with(env, td, torch.ones(b, k, dtype=torch.long))
    side = k if observation == "rss" else g
    shapes = {
        "observation": (b, 4, side, side),
        ("agents", "observation"): (b, k, 4),
        "state": (b, 4 * k),
        "coverage": (b, 1),
        "coverage_score": (b, 1),
        "fairness": (b, 1),
        ("agents", "sinr_db"): (b, k),
        ("agents", "rss_dbm"): (b, k),
        ("agents", "position_m"): (b, k, 2),
        ("agents", "crashed"): (b, k),
        ("agents", "distance_m"): (b, k),
    }
    for key, shape in shapes.items():
        assert td[key].shape == shape, key
        assert nxt[key].shape == shape, key
    assert nxt["reward"].shape == (b, 1) and nxt["agents", "reward"].shape == (b, k, 1)
    for key in ("done", "terminated", "truncated"):
        assert nxt[key].shape == (b, 1) and nxt[key].dtype == torch.bool
        assert nxt["agents", key].shape == (b, k, 1)
    assert nxt["agents", "crashed"].dtype == torch.bool
    for key in ("observation", ("agents", "observation"), "state", "coverage", "coverage_score", "fairness"):
        assert nxt[key].min() >= 0 and nxt[key].max() <= 1, key


def test_paper_preset_matches_the_design_table():
    c = UAVEnvConfig.paper()
    assert (c.num_uavs, c.num_antennas, c.num_bs, c.area_m, c.grid_size) == (32, 128, 2, 500.0, 32)
    assert (c.tx_power_w, c.pathloss_exponent, c.rician_k_db, c.num_subpaths, c.angular_spread_deg) == (20.0, 3.8, 6.0, 8, 10.0)
    assert (c.carrier_hz, c.bandwidth_hz, c.noise_figure_db, c.episode_steps) == (2.4e9, 20e6, 9.0, 200)
    assert c.step_length_m == pytest.approx(STEP_M)
    assert c.zone_m == 15.625 and c.num_zones == 1024
    assert c.coverage_range_m == pytest.approx(3 * 15.625)
    assert UAVEnvConfig.paper(num_uavs=8).num_uavs == 8 and c.replace(speed_kmh=36.0).step_length_m == pytest.approx(10.0)


# ------------------------------------------------------------------ batching and seeding
def test_scenarios_of_a_batch_are_independent():
    env_a, env_b = make_env(seed=3, num_envs=4), make_env(seed=3, num_envs=4)
    actions = random_actions(env_a, 6)
    changed = actions.clone()
    actions[:, 0], changed[:, 0] = 1, 2  # scenario 0 flies north in one env, east in the other
    for out_a, out_b in zip(run(env_a, actions), run(env_b, changed)):
        for s in (1, 2, 3):
            assert_td_equal(out_a, out_b, index=s)
        assert not torch.equal(out_a["agents", "position_m"][0], out_b["agents", "position_m"][0])
        assert not torch.equal(out_a["agents", "sinr_db"][0], out_b["agents", "sinr_db"][0])


def test_seeding_reproduces():
    actions = random_actions(make_env(), 5)
    first, again, other = (run(make_env(seed=s), actions) for s in (7, 7, 8))
    for a, b in zip(first, again):
        assert_td_equal(a, b)
    assert not torch.equal(first[0]["agents", "position_m"], other[0]["agents", "position_m"])
    assert not torch.equal(first[-1]["agents", "sinr_db"], other[-1]["agents", "sinr_db"])
    # re-seeding a used env replays the same episode
    env = make_env(seed=8)
    run(env, actions)
    env.set_seed(7)
    for a, b in zip(first, run(env, actions)):
        assert_td_equal(a, b)


def test_partial_reset_resets_only_the_flagged_scenarios():
    env = make_env(num_envs=4, episode_steps=8)
    td = env.reset()
    for _ in range(5):
        _, td = step_with(env, td, torch.tensor([[1, 1, 3, 3]] * 4))  # fly north from (0, 0), south from (500, 500)
    before = {k: v.clone() for k, v in env._state.items()}
    mask = torch.tensor([True, False, True, False])
    td["_reset"] = mask[:, None]
    # only "_reset", as TorchRL's rollouts and collectors pass it (select_reset_only): a td that also
    # holds ("agents", "position_m") would restart the flagged scenarios at those positions
    out = env.reset(td, select_reset_only=True)
    position, state = out["agents", "position_m"], env._state
    home = torch.tensor([[0.0, 0.0]] * 2 + [[500.0, 500.0]] * 2)
    assert (torch.linalg.vector_norm(position[mask] - home, dim=-1) <= 5.0 + 1e-4).all()
    assert (out["agents", "distance_m"][mask] == 0).all() and (state["steps"][mask] == 0).all()
    for key in ("position_m", "distance_m", "steps", "covered_count"):
        assert torch.equal(state[key][~mask], before[key][~mask]), key
    assert torch.equal(position[~mask], td["agents", "position_m"][~mask])
    assert (state["steps"][~mask] == 5).all()
    torch.testing.assert_close(state["distance_m"][~mask], torch.full((2, 4), 5 * STEP_M))
    # the kept scenarios truncate at their own 8th step, three steps later; the reset ones do not
    for t in range(3):
        _, out = step_with(env, out, torch.zeros(4, 4, dtype=torch.long))
    assert out["truncated"].flatten().tolist() == [False, True, False, True]


def test_truncation_after_episode_steps():
    env = make_env(episode_steps=5)
    td = env.reset()
    for t in range(1, 8):
        _, td = step_with(env, td, torch.zeros(3, 4, dtype=torch.long))
        assert td["truncated"].all().item() is (t >= 5) and td["truncated"].any().item() is (t >= 5)
        assert torch.equal(td["done"], td["truncated"]) and not td["terminated"].any()
        assert torch.equal(td["agents", "truncated"], td["truncated"][:, None].expand(3, 4, 1))
        assert torch.equal(td["agents", "done"], td["agents", "truncated"]) and not td["agents", "terminated"].any()
    rollout = make_env(episode_steps=5).rollout(12, break_when_any_done=False)
    truncated = rollout["next", "truncated"][..., 0]  # [B, T]
    assert truncated.any(0).nonzero().flatten().tolist() == [4, 9]
    assert truncated[:, [4, 9]].all()
    # after the automatic reset the distance flown and the coverage score restart at 0
    assert (rollout["agents", "distance_m"][:, [5, 10]] == 0).all()
    assert (rollout["coverage_score"][:, [5, 10]] == 0).all() and (rollout["next", "coverage_score"][:, 4] > 0).all()


@pytest.mark.parametrize("num_bs, area_m", [(2, 500.0), (1, 500.0), (2, 200.0)])
def test_start_positions_are_above_the_base_stations(num_bs, area_m):
    env = make_env(num_envs=16, num_uavs=6, num_bs=num_bs, area_m=area_m, floorplan="open")
    position = env.reset()["agents", "position_m"]  # [B, K, 2]
    far = torch.tensor([area_m, area_m])
    home = torch.stack([torch.zeros(2)] * 3 + [far if num_bs == 2 else torch.zeros(2)] * 3)
    dist = torch.linalg.vector_norm(position - home, dim=-1)
    assert (dist <= 5.0 + 1e-4).all()
    assert dist.max() > 1.0  # jittered, not stacked on the corner
    assert (position >= 0).all() and (position <= area_m).all()


# -------------------------------------------------------------------------- radio
def test_single_uav_mrt_snr_through_the_env():
    """SNR = p |h|^2 / noise with p = tx_power_w, |h|^2 synthesised here from the env's own draws."""
    env = make_env(num_envs=3, num_uavs=1, num_bs=1, num_antennas=16, floorplan="open")
    env.reset()
    xy = torch.tensor([[[40.0, 30.0]], [[120.0, 5.0]], [[5.0, 300.0]]])
    state = env._generator.get_state()
    link = env.links(xy)
    g = torch.Generator().manual_seed(0)
    g.set_state(state)
    distance = np.sqrt((xy.double().numpy() ** 2).sum(-1) + 10.0**2)  # UAV at 20 m, BS at 10 m
    beta = torch.from_numpy(hand_beta(distance)).float()[:, None, :]  # [B, NB=1, K=1]
    angle = (torch.atan2(xy[..., 1], xy[..., 0]) - math.pi / 4)[:, None, :]  # broadside towards the centre
    coef, path_angle = physics.rician_paths(beta, angle, 6.0, 8, math.radians(10.0), g)
    n = torch.arange(16, dtype=torch.float64)
    phase = -math.pi * torch.sin(path_angle.double())[..., None] * n
    h = (coef.to(torch.complex128)[..., None] * torch.exp(1j * phase)).sum(-2)  # sqrt(Nt) a(phi) = e^{j phase}
    snr = 20.0 * (h.abs() ** 2).sum(-1)[:, 0, 0] / NOISE_W
    np.testing.assert_allclose(link["sinr"][:, 0].double().numpy(), snr.numpy(), rtol=1e-4)
    np.testing.assert_allclose(link["rss_dbm"][:, 0].double().numpy(), 10 * np.log10(snr.numpy() * NOISE_W) + 30, atol=1e-3)


def test_mean_received_power_through_the_env_is_p_nt_beta():
    env = make_env(num_envs=2000, num_uavs=1, num_bs=1, num_antennas=128, floorplan="open")
    xy = torch.tensor([60.0, 80.0]).expand(2000, 1, 2)
    mean_w = env.links(xy)["received_w"][:, 0, 0].double().mean().item()
    expected_w = 20.0 * 128 * hand_beta(math.sqrt(60**2 + 80**2 + 10**2))
    assert 10 * math.log10(mean_w / expected_w) == pytest.approx(0.0, abs=0.3)


def test_zf_single_cell_env_has_no_interference_and_rzf_little():
    xy = torch.rand(16, 6, 2, generator=torch.Generator().manual_seed(0)) * 200.0
    links = {}
    for bf in ("zf", "rzf", "mrt"):  # same seed: the same channel draws for every precoder
        env = make_env(num_envs=16, num_uavs=6, num_antennas=16, num_bs=1, beamformer=bf, floorplan="open")
        links[bf] = env.links(xy)
    interference = {}
    for bf, link in links.items():
        received = link["received_w"]
        signal = torch.diagonal(received, dim1=-2, dim2=-1)
        interference[bf] = (received * (1 - torch.eye(6))).sum(-1)
        if bf == "zf":
            assert (interference[bf] <= 1e-6 * signal).all()
            np.testing.assert_allclose((link["sinr"] * NOISE_W).numpy(), signal.numpy(), rtol=1e-5)
    # RZF leaks: far above ZF's rounding level in total (per UAV it can come within 1e3 of it where
    # RZF nearly equals ZF: 985x for one of the 96 UAVs on an AMD EPYC's BLAS)
    assert (interference["rzf"] > 0).all() and interference["rzf"].sum() > 1e6 * interference["zf"].sum()
    assert interference["rzf"].sum() < 0.05 * interference["mrt"].sum()
    assert (interference["mrt"] > 0).all()


# ------------------------------------------------------------------------- rewards
@pytest.mark.parametrize("reward", ["paper", "sinr_db", "log_rate"])
def test_reward_formulas(reward):
    env = make_env(num_envs=4, num_uavs=6, reward=reward, reward_alpha=2.5, sinr_threshold_db=10.0)
    outs = run(env, random_actions(env, 8))
    above_seen = below_seen = False
    for td in outs:
        sinr_db = td["agents", "sinr_db"].double()
        sinr = 10.0 ** (sinr_db / 10.0)
        value = {"paper": 2.5 * sinr, "sinr_db": 2.5 * sinr_db, "log_rate": torch.log2(1.0 + sinr)}[reward]
        above = sinr_db > 10.0
        expected = torch.where(above, value, torch.full_like(value, -1.0))
        clear = (sinr_db - 10.0).abs() > 1e-3  # leave out float ties at the threshold
        got = td["agents", "reward"][..., 0].double()
        np.testing.assert_allclose(got[clear].numpy(), expected[clear].numpy(), rtol=1e-4)
        np.testing.assert_allclose(td["reward"][:, 0].numpy(), td["agents", "reward"][..., 0].sum(-1).numpy(), rtol=1e-5)
        above_seen |= bool(above.any())
        below_seen |= bool((~above).any())
    assert above_seen and below_seen  # both branches of the formula were exercised


# ----------------------------------------------------------- coverage and observations
def test_coverage_score_and_fairness_follow_their_definitions():
    env = make_env(num_envs=3, num_uavs=6, observation="map", episode_steps=6)
    counts = torch.zeros(3, 32 * 32)
    for t, td in enumerate(run(env, random_actions(env, 6)), start=1):
        covered_now = td["observation"][:, 3].reshape(3, -1)  # channel 3: zones covered now
        assert set(covered_now.unique().tolist()) <= {0.0, 1.0}
        counts += covered_now
        score = counts / t  # r_m = F_m / t
        torch.testing.assert_close(td["coverage"][:, 0], covered_now.mean(-1))
        torch.testing.assert_close(td["coverage_score"][:, 0], score.mean(-1))
        jain = score.sum(-1) ** 2 / (score.shape[-1] * (score**2).sum(-1))
        torch.testing.assert_close(td["fairness"][:, 0], torch.nan_to_num(jain, nan=0.0))
    assert counts.sum() > 0  # something was covered


def test_map_observation_channels():
    env = make_env(num_envs=2, num_uavs=6, observation="map", floorplan="paper_hall")
    _, td = step_with(env, env.reset(), torch.full((2, 6), 2, dtype=torch.long))
    obs, position = td["observation"], td["agents", "position_m"]
    walls = obs[:, 0]
    # the wall x = 250 (from y = 0) runs along the east border of (row 0, column 15): code 1/3 (east only)
    assert (walls[:, 0, 15] == 1 / 3).all() and (walls[:, 0, 16] == 0).all() and (walls[:, 0, 0] == 0).all()
    zone = (position / 15.625).floor().long().clamp(0, 31)  # (column, row)
    for s in range(2):
        expected = {(int(r), int(c)) for c, r in zone[s]}
        assert set(map(tuple, obs[s, 1].nonzero().tolist())) == expected  # UAV occupancy


def test_rss_observation_history_and_agent_features():
    env = make_env(num_envs=2, num_uavs=4, sinr_threshold_db=0.0)
    td = env.reset()
    prev = td["observation"]
    for action in random_actions(env, 4):
        _, td = step_with(env, td, action)
        obs = td["observation"]
        assert torch.equal(obs[:, :3], prev[:, 1:])  # the newest slot is last
        prev = obs
        rss = td["agents", "rss_dbm"]
        scaled = (rss.clamp(-120.0, -40.0) + 120.0) / 80.0
        torch.testing.assert_close(torch.diagonal(obs[:, -1], dim1=-2, dim2=-1), scaled)  # R[k, k] is UAV k's RSS
        feats, position = td["agents", "observation"], td["agents", "position_m"]
        torch.testing.assert_close(feats[..., :2], position / 500.0)
        torch.testing.assert_close(feats[..., 2], scaled)
        assert torch.equal(feats[..., 3], (td["agents", "sinr_db"] >= 0.0).float())
        assert torch.equal(td["state"], feats.transpose(1, 2).reshape(2, -1))


def test_crashes_and_distance_flown():
    env = make_env(num_envs=4, num_uavs=4, floorplan="paper_hall", num_actions=9)
    td, flown = env.reset(), torch.zeros(4, 4)
    for action in random_actions(env, 12, seed=1):
        before = td["agents", "position_m"]
        _, td = step_with(env, td, action)
        after = td["agents", "position_m"]
        moved = (after != before).any(-1)
        step = torch.linalg.vector_norm(after - before, dim=-1)
        torch.testing.assert_close(step[moved], torch.full_like(step[moved], STEP_M), rtol=0, atol=1e-4)  # float32 near 500 m
        # near the corners every cancelled move is a crash, and only moves can crash
        assert torch.equal(td["agents", "crashed"], (action != 0) & ~moved)
        flown += moved.float() * STEP_M
        torch.testing.assert_close(td["agents", "distance_m"], flown, rtol=1e-5, atol=1e-4)


# ---------------------------------------------------------------------- validation
BAD_CONFIGS = [
    (dict(num_uavs=0), ["num_uavs", "0"]),
    (dict(num_uavs=-3), ["num_uavs", "-3"]),
    (dict(speed_kmh=-1.0), ["speed_kmh", "-1.0"]),
    (dict(beamformer="foo"), ["beamformer", "'foo'"]),
    (dict(floorplan="nope"), ["floorplan", "'nope'"]),
    (dict(beamformer="zf", num_uavs=9, num_antennas=8), ["beamformer", "'zf'", "9", "8"]),
    (dict(num_actions=7), ["num_actions", "7"]),
    (dict(observation="pixels"), ["observation", "'pixels'"]),
    (dict(reward="money"), ["reward", "'money'"]),
    (dict(foo=1), ["foo"]),
]


@pytest.mark.parametrize("overrides, needles", BAD_CONFIGS, ids=[str(o) for o, _ in BAD_CONFIGS])
def test_bad_config_raises_value_error_naming_field_and_value(overrides, needles):
    base = UAVEnvConfig.paper(num_uavs=4, num_antennas=8)
    snapshot = base.to_dict()
    with pytest.raises(ValueError) as info:
        base.replace(**overrides)
    for needle in needles:
        assert needle in str(info.value)
    assert base.to_dict() == snapshot
    with pytest.raises(ValueError):
        UAVNavigationEnv(base, num_envs=2, **overrides)


@pytest.mark.parametrize("num_envs", [0, -1, 1.5, True])
def test_bad_num_envs(num_envs):
    with pytest.raises(ValueError, match="num_envs"):
        UAVNavigationEnv(num_envs=num_envs, num_uavs=4, num_antennas=8)




@pytest.mark.parametrize("what", [w for w in MALFORMED_PLANS if w != "near a corner"])  # scaled to 500 m: 21 m off
def test_malformed_floorplan_file_raises(write_floorplan, what):
    content, needle = MALFORMED_PLANS[what]
    with pytest.raises(ValueError) as info:
        make_env(floorplan=write_floorplan(content))
    assert needle in str(info.value)


def _snapshot(env):
    return (
        {k: v.clone() for k, v in env._state.items()},
        {k: v.clone() for k, v in env._obs.items()},
        env._generator.get_state().clone(),
    )


@pytest.mark.parametrize(
    "num_actions, bad, needle",
    [
        (5, torch.full((3, 4), 5), "5"),
        (5, torch.full((3, 4), -1), "-1"),
        (9, torch.full((3, 4), 9), "9"),
        (5, torch.full((3, 4), 1.0), "float"),
    ],
)
def test_bad_actions_raise_and_change_nothing(num_actions, bad, needle):
    env, twin = make_env(num_actions=num_actions), make_env(num_actions=num_actions)
    td, td_twin = env.reset(), twin.reset()
    good = torch.tensor([[1, 2, 0, 4]] * 3)
    _, td = step_with(env, td, good)
    _, td_twin = step_with(twin, td_twin, good)
    state, obs, rng = _snapshot(env)
    with pytest.raises(ValueError) as info:
        step_with(env, td, bad)
    assert "action" in str(info.value) and needle in str(info.value)
    state_after, obs_after, rng_after = _snapshot(env)
    assert torch.equal(rng, rng_after)
    for key in state:
        assert torch.equal(state[key], state_after[key]), key
    for key in obs:
        assert torch.equal(obs[key], obs_after[key]), key
    # and the next valid step is the one an env that never saw the bad action takes
    _, a = step_with(env, td, good)
    _, b = step_with(twin, td_twin, good)
    assert_td_equal(a, b)


def test_coverage_reward_hand_computed():
    """reward=coverage: 16 zones of 25 m (centres 12.5, 37.5, ...), R_c = 20 m, everyone hovers.

    UAV0 at (25, 25) covers zones 0, 1, 4, 5 (17.7 m each); UAV1 at (37.5, 37.5) covers zone 5 only
    (0 m; its neighbours are 25 m away); UAV2 has no link (SINR 0.1 < 1, i.e. below 0 dB): -1, and it
    covers nothing. Zone 5 is shared: UAV0's share 1 + 1 + 1 + 1/2 = 3.5, UAV1's 1/2; each divided
    by the zones of one disk, pi 20^2 / 25^2. Team reward: the 4 covered zones / that, minus 1.
    """
    env = UAVNavigationEnv(num_envs=1, num_uavs=3, num_antennas=4, area_m=100.0, grid_size=4, floorplan="open",
                           coverage_range_m=20.0, reward="coverage", seed=0)
    links = env.links
    env.links = lambda position_m: {**links(position_m), "sinr": torch.tensor([[10.0, 10.0, 0.1]])}
    td = env.reset()
    env._state["position_m"] = torch.tensor([[[25.0, 25.0], [37.5, 37.5], [87.5, 87.5]]])
    td["agents", "action"] = torch.zeros(1, 3, dtype=torch.long)  # hover
    nxt = env.step(td)["next"]
    disk = math.pi * 20.0**2 / 25.0**2
    torch.testing.assert_close(nxt["agents", "reward"].flatten(), torch.tensor([3.5 / disk, 0.5 / disk, -1.0]))
    torch.testing.assert_close(nxt["reward"], torch.tensor([[4.0 / disk - 1.0]]))
    torch.testing.assert_close(nxt["coverage"], torch.tensor([[4.0 / 16]]))

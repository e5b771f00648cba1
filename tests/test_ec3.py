"""DRL-EC3's JSAC state, its pure reward functions and the "clip" wall rule, against hand computations."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from conftest import random_continuous_moves
from hypothesis import strategies as st

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv, state_size
from uav_torchrl.envs import ec3
from uav_torchrl.world import border_hit_fraction, clip_move, first_wall_hit_fraction

WALL = torch.tensor([[50.0, 0.0, 50.0, 100.0]])  # x = 50, the full height of a 100 m area


def test_jsac_reward_by_hand():
    """f = 0.8, 3 of 4 PoIs covered, slot energies 1 + [0, 0.5, 1] = 4.5: 0.8 * 3 / 4.5 = 8/15, one crash -2."""
    covered = torch.tensor([[True, True, False, True]])
    energy = ec3.slot_energy(torch.tensor([[0.0, 10.0, 20.0]]), step_length_m=20.0, hover_energy=1.0)
    torch.testing.assert_close(energy, torch.tensor([[1.0, 1.5, 2.0]]))
    crashed = torch.tensor([[False, False, True]])
    reward = ec3.jsac_reward(torch.tensor([0.8]), covered, energy, crashed, penalty=2.0)
    torch.testing.assert_close(reward, torch.tensor([8 / 15 - 2.0]))


def test_jsac_state_in_the_env_by_hand():
    """2 x 2 zones of 50 m, R_c = 30 m, 40 m moves, hover energy 0.1, 10 slots (max energy 10 x 1.1 = 11).

    After one slot: UAV0 at (5,25) hovers (covers zone 0), UAV1 flies east 20 m from (50,75) to
    (70,75) (covers zone 3): scores F/t = [1,0,0,1], covered [1,0,0,1], x = [.05, .7],
    y = [.25, .75], energy used [0.1, 0.6] / 11.
    """
    env = UAVNavigationEnv(
        num_envs=1, num_uavs=2, num_antennas=4, area_m=100.0, grid_size=2, floorplan="open",
        coverage_range_m=30.0, sinr_threshold_db=-200.0, speed_kmh=144.0, action_mode="continuous",
        reward="drl_ec3", ec3_hover_energy=0.1, episode_steps=10, state="jsac", seed=0,
    )
    assert state_size(env.config) == 2 * 4 + 3 * 2
    assert env.observation_spec["state"].shape == (1, 14)
    td = env.reset()
    env._state["position_m"] = torch.tensor([[[5.0, 25.0], [50.0, 75.0]]])
    td["agents", "action"] = torch.tensor([[[0.0, 0.0], [0.0, 0.5]]])
    nxt = env.step(td)["next"]
    want = torch.tensor([[1, 0, 0, 1, 1, 0, 0, 1, 0.05, 0.7, 0.25, 0.75, 0.1 / 11, 0.6 / 11]])
    torch.testing.assert_close(nxt["state"], want)
    # slot 2: both hover; scores F/2 = [1, 0, 0, 1] still (both zones covered twice), energy + 0.1 each
    nxt["agents", "action"] = torch.zeros(1, 2, 2)
    nxt = env.step(nxt)["next"]
    torch.testing.assert_close(nxt["state"][0, 12:], torch.tensor([0.2 / 11, 0.7 / 11]))
    # the reset puts the energy and the scores back to 0
    fresh = env.reset()["state"]
    assert fresh[0, :8].abs().sum() == 0 and fresh[0, 12:].abs().sum() == 0


def test_uav_state_is_the_default():
    config = UAVEnvConfig.paper(num_uavs=3)
    assert config.state == "uav" and state_size(config) == 12


@pytest.mark.parametrize(
    "field, value, match",
    [("state", "map", "state"), ("wall_rule", "slide", "wall_rule"), ("wall_rule", "clip", "continuous")],
)
def test_bad_fields_name_themselves(field, value, match):
    with pytest.raises(ValueError, match=match):
        UAVEnvConfig.paper(**{field: value})


def test_drl_ec3_needs_a_positive_hover_energy():
    with pytest.raises(ValueError, match="ec3_hover_energy"):
        UAVEnvConfig.paper(reward="drl_ec3", ec3_hover_energy=0.0)


def test_first_hit_and_border_fractions_by_hand():
    start = torch.tensor([[40.0, 50.0], [40.0, 50.0], [40.0, 40.0], [60.0, 10.0]])
    end = torch.tensor([[60.0, 50.0], [20.0, 50.0], [60.0, 60.0], [70.0, 10.0]])
    torch.testing.assert_close(first_wall_hit_fraction(start, end, WALL), torch.tensor([0.5, math.inf, 0.5, math.inf]))
    # a move along the wall touches it from the start
    along = first_wall_hit_fraction(torch.tensor([50.0, 20.0]), torch.tensor([50.0, 30.0]), WALL)
    assert along.item() == 0.0
    # border: 5 m of room ahead for a 20 m move east; a move that stays inside never reaches it
    t = border_hit_fraction(torch.tensor([[95.0, 10.0], [95.0, 10.0], [10.0, 4.0]]),
                            torch.tensor([[20.0, 0.0], [-20.0, 0.0], [3.0, -8.0]]), 100.0)
    torch.testing.assert_close(t, torch.tensor([0.25, math.inf, 0.5]))


def test_clip_move_by_hand():
    """Cut 0.5 m before the wall x = 50 or the border; free moves are made in full."""
    position = torch.tensor([[[40.0, 50.0], [40.0, 50.0], [40.0, 40.0], [95.0, 10.0], [49.5, 50.0]]])
    move = torch.tensor([[[20.0, 0.0], [-20.0, 0.0], [20.0, 20.0], [20.0, 0.0], [-10.0, 0.0]]])
    new, hit, flown = clip_move(position, move, WALL, 100.0, margin_m=0.5)
    d = 0.5 / math.sqrt(2.0)  # the diagonal move stops 0.5 m before (50, 50) along its path
    want = torch.tensor([[[49.5, 50.0], [20.0, 50.0], [50.0 - d, 50.0 - d], [99.5, 10.0], [39.5, 50.0]]])
    torch.testing.assert_close(new, want)
    assert hit.tolist() == [[True, False, True, True, False]]
    torch.testing.assert_close(flown, torch.tensor([[9.5, 20.0, math.hypot(10, 10) - 0.5, 4.5, 10.0]]))


def test_clip_rule_in_the_env():
    """The env with wall_rule=clip: a UAV at (5, 25) flying 40 m west stops at x = 0.5, flagged."""
    env = UAVNavigationEnv(
        num_envs=1, num_uavs=1, num_antennas=4, area_m=100.0, grid_size=2, floorplan="open",
        coverage_range_m=30.0, sinr_threshold_db=-200.0, speed_kmh=144.0, action_mode="continuous",
        reward="drl_ec3", wall_rule="clip", seed=0,
    )
    td = env.reset()
    env._state["position_m"] = torch.tensor([[[5.0, 25.0]]])
    td["agents", "action"] = torch.tensor([[[math.pi, 1.0]]])
    nxt = env.step(td)["next"]
    torch.testing.assert_close(nxt["agents", "position_m"], torch.tensor([[[0.5, 25.0]]]), atol=1e-5, rtol=0)
    assert nxt["agents", "crashed"].item()
    torch.testing.assert_close(nxt["agents", "distance_m"], torch.tensor([[4.5]]), atol=1e-5, rtol=0)


_HALL: dict[str, UAVNavigationEnv] = {}


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(floorplan=st.sampled_from(["paper_hall", "maze"]), seed=st.integers(0, 2**31 - 1))
def test_clipped_moves_never_cross_walls(floorplan, seed):
    """Random 20 m moves under the clip rule: never through a wall or out of the hall, never longer
    than commanded, along the commanded heading, and in full wherever the path is free."""
    if floorplan not in _HALL:
        _HALL[floorplan] = UAVNavigationEnv(
            num_envs=8, num_uavs=6, num_antennas=4, floorplan=floorplan, action_mode="continuous",
            wall_rule="clip", start="random", speed_kmh=72.0, episode_steps=1000, seed=0,
        )
    for before, target, after, blocked, td in random_continuous_moves(_HALL[floorplan], seed):
        heading = (target - before) / torch.linalg.vector_norm(target - before, dim=-1, keepdim=True).clamp_min(1e-12)
        flown = torch.linalg.vector_norm(after - before, dim=-1)
        assert (flown <= torch.linalg.vector_norm(target - before, dim=-1) + 1e-3).all()
        # the UAV moved along its heading: after - before is flown x heading
        torch.testing.assert_close(after - before, flown[..., None] * heading, atol=1e-3, rtol=0)
        assert torch.equal(td["agents", "crashed"], blocked)
        assert torch.isclose(after, target, atol=1e-3).all(-1)[~blocked].all()

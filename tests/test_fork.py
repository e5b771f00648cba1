"""Forking scenarios (UAVNavigationEnv.fork, GoalActions.fork) and the per-scenario streams."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs import TransformedEnv

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.envs.goals import GOAL_KEY, GoalActions
from uav_torchrl.envs.streams import ScenarioStreams, mix64, scenario_keys

# bitwise repetition needs per-scenario tensors that the CPU kernels vectorise alike in any batch: K = 16 does
SMALL = UAVEnvConfig.paper(num_uavs=16, num_antennas=16, episode_steps=30)


def test_mix64_is_splitmix64_by_hand():
    # splitmix64(0) with state 0 -> first output 0xE220A8397B1DCDAF: the finaliser of 0x9E3779B97F4A7C15
    x = torch.tensor([-7046029254386353131])
    assert int(mix64(x)) == 0xE220A8397B1DCDAF - 2**64


def test_streams_are_uniform_and_normal():
    s = ScenarioStreams(scenario_keys(0, 4))
    u = s.uniform((4, 50_000))
    assert 0.0 < float(u.min()) and float(u.max()) < 1.0
    assert abs(float(u.mean()) - 0.5) < 0.005 and abs(float(u.var()) - 1 / 12) < 0.002
    z = s.normal((4, 50_001))
    assert abs(float(z.mean())) < 0.01 and abs(float(z.std()) - 1.0) < 0.01
    assert abs(float((z.abs() < 1.0).float().mean()) - math.erf(1 / math.sqrt(2))) < 0.005
    # scenarios and successive calls differ; a copied (key, counter) repeats
    assert not torch.equal(u[0], u[1])
    t = ScenarioStreams(scenario_keys(0, 4))
    assert torch.equal(t.uniform((4, 50_000)), u)


def _walk(env, steps, gen):
    out = None
    for _ in range(steps):
        out = env.simulate_step(torch.randint(0, env.config.num_actions, (env.num_envs, env.config.num_uavs), generator=gen))
    return out


def test_a_fork_repeats_the_original_exactly_whatever_its_batch():
    source = UAVNavigationEnv(SMALL, num_envs=3, seed=5, rng="scenario")
    source.reset()
    gen = torch.Generator().manual_seed(1)
    _walk(source, 7, gen)
    target = UAVNavigationEnv(SMALL, num_envs=5, seed=123, rng="scenario")
    target.reset()
    index = torch.tensor([2, 0, 2, 1, 2])
    obs = source.fork(target, index)
    assert torch.equal(obs["agents", "position_m"], source._obs["agents/position_m"][index])
    for _ in range(SMALL.episode_steps - 7):
        action = torch.randint(0, 5, (3, SMALL.num_uavs), generator=gen)
        a, b = source.simulate_step(action), target.simulate_step(action[index])
        for key in ("agents/position_m", "agents/sinr_db", "coverage_score", "reward", "truncated"):
            assert torch.equal(a[key][index], b[key]), key
    assert bool(b["truncated"].all())


def test_forks_are_independent_after_the_fork():
    source = UAVNavigationEnv(SMALL, num_envs=1, seed=2, rng="scenario")
    source.reset()
    _walk(source, 3, torch.Generator().manual_seed(0))
    target = UAVNavigationEnv(SMALL, num_envs=2, seed=9, rng="scenario")
    source.fork(target, torch.tensor([0, 0]))
    before = source._state["position_m"].clone()
    hover = torch.zeros(2, SMALL.num_uavs, dtype=torch.long)
    east = hover.clone()
    east[1] = 2
    out = target.simulate_step(east)  # fork 1 flies east, fork 0 hovers
    assert torch.equal(out["agents/position_m"][0], before[0])
    assert not torch.equal(out["agents/position_m"][1], before[0])
    assert torch.equal(source._state["position_m"], before)  # the source did not move
    # same positions and streams -> same fading: fork 0 and a hovering source agree on the links
    a = source.simulate_step(hover[:1])
    assert torch.equal(a["agents/sinr_db"][0], out["agents/sinr_db"][0])


def test_batch_scenarios_of_one_seed_differ_but_a_seed_repeats():
    a = UAVNavigationEnv(SMALL, num_envs=2, seed=4, rng="scenario").reset()
    b = UAVNavigationEnv(SMALL, num_envs=2, seed=4, rng="scenario").reset()
    assert torch.equal(a["agents", "position_m"], b["agents", "position_m"])
    assert not torch.equal(a["agents", "position_m"][0], a["agents", "position_m"][1])


def test_fork_bad_input():
    source = UAVNavigationEnv(SMALL, num_envs=2, seed=0, rng="scenario")
    with pytest.raises(ValueError, match="reset the source"):
        source.fork(UAVNavigationEnv(SMALL, num_envs=2, seed=0, rng="scenario"), torch.tensor([0, 1]))
    source.reset()
    with pytest.raises(ValueError, match="rng='scenario'"):
        source.fork(UAVNavigationEnv(SMALL, num_envs=2, seed=0), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="same config"):
        source.fork(UAVNavigationEnv(SMALL.replace(num_uavs=4), num_envs=2, seed=0, rng="scenario"), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="index must hold"):
        source.fork(UAVNavigationEnv(SMALL, num_envs=2, seed=0, rng="scenario"), torch.tensor([0, 2]))
    with pytest.raises(ValueError, match="rng="):
        UAVNavigationEnv(SMALL, rng="philox")


def _decision_env(num_envs, seed, config=SMALL):
    base = UAVNavigationEnv(config, num_envs=num_envs, seed=seed, rng="scenario")
    transform = GoalActions(base, decision_every=5, cell_stride=4)
    transform.set_seed(seed)
    return TransformedEnv(base, transform)


@pytest.mark.parametrize("floorplan", ["paper", "generated"])
def test_a_forked_decision_env_repeats_the_decisions_and_the_score(floorplan):
    config = SMALL.replace(floorplan=floorplan, plan_pool_size=4, plan_pool_seed=7) if floorplan == "generated" else SMALL
    source, target = _decision_env(2, 3, config), _decision_env(4, 11, config)
    td = source.reset()
    gen = torch.Generator().manual_seed(0)
    cells = source.transform.grid.num_cells

    def goals(n):
        return torch.randint(0, cells + 1, (n, config.num_uavs), generator=gen)

    td = source.step(td.set(GOAL_KEY, goals(2)))["next"]
    index = torch.tensor([1, 0, 1, 1])
    forked = source.transform.fork(target.transform, index)
    for key in ("team_map", "team_cells", ("agents", "team_obs"), ("agents", "goal_mask"), ("agents", "rank")):
        assert torch.equal(forked[key], td[key][index]), key
    total_a, total_b = torch.zeros(2, 1), torch.zeros(4, 1)
    for _ in range(config.episode_steps // 5 - 1):
        g = goals(2)
        td = source.step(td.set(GOAL_KEY, g))["next"]
        forked = target.step(forked.set(GOAL_KEY, g[index]))["next"]
        total_a, total_b = total_a + td["reward"], total_b + forked["reward"]
        assert torch.equal(td["reward"][index], forked["reward"])
        assert torch.equal(td["team_map"][index], forked["team_map"])
    assert bool(forked["done"].all())
    assert torch.equal(td["coverage_score"][index], forked["coverage_score"])

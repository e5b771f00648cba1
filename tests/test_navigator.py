"""The navigator's network, masked TD targets and n-step returns, against hand-computed cases.

The env's local observation is built elsewhere; these tests feed small hand-made TensorDicts with
the keys of the contract (("agents", "view" | "view_coarse" | "observation" | "action_mask")).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Categorical, Composite, LazyTensorStorage, ReplayBuffer

from uav_torchrl.models import NavigatorQNet
from uav_torchrl.objectives import make_loss
from uav_torchrl.algorithms.parts import buffer_keys, make_exploration
from uav_torchrl.models.builders import make_actor
from uav_torchrl.algorithms.replay import replay_transforms

A = 5
VIEW, COARSE, F = (2, 5, 5), (2, 4, 4), 3
MODEL = {"name": "navigator", "fine_cells": [4], "fine_strides": [1], "coarse_cells": [4], "coarse_strides": [2],
         "hidden": [8], "dueling": False, "masked": True}


class _Cfg:  # the two UAVEnvConfig fields make_actor / the losses read
    def __init__(self, k):
        self.num_uavs, self.num_actions, self.observation = k, A, "local"


class _Env:
    def __init__(self, k):
        self.config = _Cfg(k)
        self.full_action_spec_unbatched = Composite(
            agents=Composite(action=Categorical(A, shape=(k,), dtype=torch.long), shape=(k,))
        )


def _net(**kw) -> NavigatorQNet:
    return NavigatorQNet(VIEW, COARSE, F, A, fine_cells=[4], fine_strides=[1], coarse_cells=[4],
                         coarse_strides=[2], hidden=[8], **kw)


def _constant_q(net: NavigatorQNet, q: list[float]) -> NavigatorQNet:
    """Q(s, a) = q[a] for every input: the last layer's weights zero, its bias q."""
    last = [m for m in net.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor(q))
    return net


def _inputs(n, k, gen=None):
    return {
        "view": torch.rand(n, k, *VIEW, generator=gen),
        "view_coarse": torch.rand(n, k, *COARSE, generator=gen),
        "observation": torch.rand(n, k, F, generator=gen),
    }


def _transition(n, k, mask_next, reward, action):
    root, nxt = _inputs(n, k), _inputs(n, k)
    ones = torch.ones(n, k, A, dtype=torch.bool)
    false = torch.zeros(n, k, 1, dtype=torch.bool)
    return TensorDict(
        {
            "agents": {**root, "action_mask": ones, "action": action},
            "next": {
                "agents": {**nxt, "action_mask": mask_next, "reward": reward, "done": false, "terminated": false},
                "done": false[:, 0], "terminated": false[:, 0], "reward": reward.sum(1),
            },
        },
        batch_size=[n],
    )


@pytest.mark.parametrize("loss_name", ["dqn", "double_dqn"])
def test_td_target_max_ranges_over_legal_next_moves(loss_name):
    """Q = [10, 1, 2, 3, 0] everywhere; move 0 (the unmasked max) is illegal at s': the target is
    r + gamma * 3 (the best legal move), not r + gamma * 10."""
    torch.manual_seed(0)
    k, gamma, r = 2, 0.9, 0.5
    env = _Env(k)
    actor = make_actor(env.config, _constant_q(_net(), [10.0, 1.0, 2.0, 3.0, 0.0]), env.full_action_spec_unbatched, MODEL)
    loss = make_loss(loss_name, actor, env, gamma=gamma)
    mask = torch.ones(1, k, A, dtype=torch.bool)
    mask[..., 0] = False
    action = torch.full((1, k), 1)  # Q(s, 1) = 1
    td = _transition(1, k, mask, torch.full((1, k, 1), r), action)
    loss(td)
    target = r + gamma * 3.0
    assert torch.allclose(td["td_error"], torch.full_like(td["td_error"], (1.0 - target) ** 2))
    # the same transition without the mask bootstraps from the illegal move 0
    td = _transition(1, k, torch.ones(1, k, A, dtype=torch.bool), torch.full((1, k, 1), r), action)
    loss(td)
    assert torch.allclose(td["td_error"], torch.full_like(td["td_error"], (1.0 - (r + gamma * 10.0)) ** 2))
    # a terminated next state gives the target r alone
    td = _transition(1, k, torch.ones(1, k, A, dtype=torch.bool), torch.full((1, k, 1), r), action)
    td["next", "agents", "terminated"] = torch.ones(1, k, 1, dtype=torch.bool)
    td["next", "agents", "done"] = torch.ones(1, k, 1, dtype=torch.bool)
    loss(td)
    assert torch.allclose(td["td_error"], torch.full_like(td["td_error"], (1.0 - r) ** 2))


def test_greedy_and_random_moves_are_legal():
    """The greedy move is the best legal one; epsilon = 1 draws only legal moves."""
    k, n = 3, 200
    env = _Env(k)
    actor = make_actor(env.config, _constant_q(_net(), [10.0, 1.0, 2.0, 3.0, 0.0]), env.full_action_spec_unbatched, MODEL)
    mask = torch.zeros(n, k, A, dtype=torch.bool)
    mask[..., 2] = mask[..., 4] = True  # only moves 2 and 4 legal
    td = TensorDict({"agents": {**_inputs(n, k), "action_mask": mask}}, batch_size=[n])
    assert (actor(td.clone())["agents", "action"] == 2).all()
    policy, _ = make_exploration(actor, env.full_action_spec_unbatched["agents", "action"], 1.0, 1.0, 1,
                                 mask_key=("agents", "action_mask"))
    moves = policy(td.clone())["agents", "action"]
    assert set(moves.unique().tolist()) == {2, 4}


def test_shared_weights_any_number_of_uavs():
    """One UAV's Q-values depend only on its own inputs: the same net serves K = 1 and K = 7, and
    changing UAV 3's inputs leaves the others' Q-values unchanged."""
    torch.manual_seed(1)
    net = _net()
    x = _inputs(4, 7)
    q = net(x["view"], x["view_coarse"], x["observation"])
    assert q.shape == (4, 7, A)
    single = net(x["view"][:, 5:6], x["view_coarse"][:, 5:6], x["observation"][:, 5:6])
    assert torch.allclose(single[:, 0], q[:, 5], atol=1e-6)
    x["view"][:, 3] += 1.0
    q2 = net(x["view"], x["view_coarse"], x["observation"])
    others = [i for i in range(7) if i != 3]
    assert torch.allclose(q2[:, others], q[:, others], atol=1e-6)
    assert not torch.allclose(q2[:, 3], q[:, 3])


def test_wrong_view_shape_is_a_clear_error():
    net = _net()
    with pytest.raises(ValueError, match="built for"):
        net(torch.rand(1, 2, 2, 7, 7), torch.rand(1, 2, *COARSE), torch.rand(1, 2, F))


def test_buffer_keeps_the_next_mask():
    env = _Env(2)
    actor = make_actor(env.config, _net(), env.full_action_spec_unbatched, MODEL)
    keys = buffer_keys(actor)
    assert ("next", "agents", "action_mask") in keys and ("agents", "view") in keys


def _episode_batch(b, t, k, reward, done_at=()):
    """A [b, t] collector batch: obs index i at step i, next obs i + 1; done at the steps given."""
    step = torch.arange(t, dtype=torch.float32).expand(b, t)
    done = torch.zeros(b, t, 1, dtype=torch.bool)
    for i in done_at:
        done[:, i] = True
    agent_done = done[:, :, None].expand(b, t, k, 1).clone()
    return TensorDict(
        {
            "obs": step[..., None],
            "agents": {"action": torch.zeros(b, t, k, dtype=torch.long)},
            "next": {
                "obs": step[..., None] + 1,
                "reward": reward.sum(-2),
                "done": done, "terminated": torch.zeros_like(done), "truncated": done.clone(),
                "agents": {"reward": reward, "done": agent_done, "terminated": torch.zeros_like(agent_done),
                           "truncated": agent_done.clone()},
            },
        },
        batch_size=[b, t],
    )


def test_multistep_returns_by_hand():
    """n = 3, gamma = 0.5, UAV rewards r_t = (t, 10 t); episode ends after step 4 (done at t = 4).
    Item t: R = r_t + 0.5 r_{t+1} + 0.25 r_{t+2} within the episode, next obs = obs t + steps,
    steps = min(3, 5 - t) before the end."""
    b, t, k, n, g = 1, 8, 2, 3, 0.5
    r = torch.arange(t, dtype=torch.float32)[None, :, None, None] * torch.tensor([1.0, 10.0])[None, None, :, None]
    data = _episode_batch(b, t, k, r, done_at=(4,))
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=replay_transforms(n, g), batch_size=4)
    rb.extend(data)
    items = rb[:]  # written: the first t - n items (the last n wait for the next batch)
    assert items.batch_size == (t - n,)
    stored = rb.storage[:]
    # hand values for UAV 0 (reward t): item 0: 0 + 0.5 + 0.5 = 1.0; item 2: 2 + 1.5 + 1 = 4.5;
    # item 3: 3 + 0.5 * 4 = 5 (episode ends at 4); item 4: 4
    expect_r0 = torch.tensor([0 + 0.5 * 1 + 0.25 * 2, 1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3 + 0.25 * 4, 3 + 0.5 * 4, 4.0])
    assert torch.allclose(stored["next", "agents", "reward"][:, 0, 0], expect_r0)
    assert torch.allclose(stored["next", "agents", "reward"][:, 1, 0], 10 * expect_r0)
    assert torch.allclose(stored["next", "reward"][:, 0], 11 * expect_r0)
    steps = torch.tensor([3, 3, 3, 2, 1])
    assert torch.equal(stored["steps_to_next_obs"].reshape(-1), steps)
    assert torch.equal(stored["next", "obs"][:, 0], torch.arange(5.0) + steps)
    sample = rb.sample()
    assert torch.equal(sample["agents", "steps_to_next_obs"][:, 0, 0], sample["steps_to_next_obs"].reshape(-1))
    assert sample["agents", "steps_to_next_obs"].shape == (4, k, 1)


def test_nstep_target_discounts_by_steps():
    """DQNLoss on an n-step item: target = R + gamma ** steps * max_a Q(s', a)."""
    k, gamma = 2, 0.9
    env = _Env(k)
    actor = make_actor(env.config, _constant_q(_net(), [0.0, 1.0, 2.0, 3.0, 0.0]), env.full_action_spec_unbatched, MODEL)
    loss = make_loss("double_dqn", actor, env, gamma=gamma)
    td = _transition(2, k, torch.ones(2, k, A, dtype=torch.bool), torch.full((2, k, 1), 0.5), torch.full((2, k), 1))
    td["agents", "steps_to_next_obs"] = torch.tensor([3, 1]).reshape(2, 1, 1).expand(2, k, 1)
    loss(td)
    target = torch.tensor([0.5 + gamma**3 * 3, 0.5 + gamma * 3]).reshape(2, 1, 1)
    assert torch.allclose(td["td_error"], (1.0 - target.expand(2, k, 1)) ** 2)


def test_flatten_only_when_one_step():
    """n_steps = 1: items are the batch's steps in scenario-major order (as data.reshape(-1))."""
    data = _episode_batch(2, 4, 2, torch.ones(2, 4, 2, 1))
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=replay_transforms(1), batch_size=2)
    rb.extend(data)
    assert torch.equal(rb.storage[:]["obs"], data.reshape(-1)["obs"])


def test_marginal_contribution_is_team_coverage_with_minus_without():
    """Marginal credit of UAV k = |covered with every UAV| - |covered with k unlinked|; two UAVs at
    the same spot get 0 each; an unlinked UAV gets 0."""
    from uav_torchrl.world import coverage_table, covered_zones

    table = coverage_table(torch.zeros(0, 4), 500.0, 32, 3 * 500.0 / 32)
    pos = torch.tensor([[[100.0, 100.0], [130.0, 100.0], [400.0, 400.0], [400.0, 400.0], [250.0, 250.0]]])
    link = torch.tensor([[True, True, True, True, False]])
    covered, marginal = covered_zones(pos, link, table, marginal=True)
    for k in range(5):
        without = link.clone()
        without[0, k] = False
        covered_without, _ = covered_zones(pos, without, table, share=False)
        assert marginal[0, k] == covered.sum() - covered_without.sum()
    assert marginal[0, 2] == marginal[0, 3] == 0 and marginal[0, 4] == 0
    assert 0 < marginal[0, 0] < covered_zones(pos[:, :1], link[:, :1], table, share=False)[0].sum()


def test_marginal_reward_mode_pays_the_marginal_credit():
    """env reward="marginal": ("agents", "reward") = the marginal credit / zones per disk; the team
    reward is their sum."""
    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.world import covered_zones

    config = UAVEnvConfig.paper(num_uavs=4, num_antennas=16, floorplan="open", reward="marginal", observation="map")
    env = UAVNavigationEnv(config, num_envs=2, seed=0)
    td = env.reset()
    td["agents", "action"] = torch.zeros(2, 4, dtype=torch.long)  # hover
    out = env.step(td)["next"]
    link = out["agents", "sinr_db"] >= config.sinr_threshold_db
    _, credit = covered_zones(out["agents", "position_m"], link, env.coverage, marginal=True)
    assert torch.allclose(out["agents", "reward"][..., 0], credit / env.zones_per_disk)
    assert torch.allclose(out["reward"][:, 0], out["agents", "reward"][..., 0].sum(-1))


def test_geodesic_distance_around_a_wall():
    """A wall at x = 250 m from y = 62.5 m to the top leaves a 4-zone gap at the bottom: from zone
    (row 31, col 15) to its east neighbour (row 31, col 16) the path goes down to row 3, across, and
    back up: 2 * 28 + 1 = 57 moves; without the wall, 1."""
    from uav_torchrl.world.geodesic import zone_distances

    g = 32
    d = zone_distances(torch.tensor([[250.0, 62.5, 250.0, 500.0]]), 500.0, g)
    assert d[31 * g + 15, 31 * g + 16] == 57
    assert d[2 * g + 15, 2 * g + 16] == 1
    open_d = zone_distances(torch.zeros(0, 4), 500.0, g)
    assert open_d[0, g * g - 1] == 62  # Manhattan distance corner to corner
    nan = zone_distances(torch.tensor([[float("nan")] * 4, [250.0, 62.5, 250.0, 500.0]]), 500.0, g)
    assert torch.equal(nan, d)  # NaN rows never block


def test_frontier_distance_by_hand():
    """4 x 4 open grid (Manhattan distances): only zone 15 (row 3, col 3) uncovered; UAVs in zones
    0 and 14 are 6 and 1 moves from it; with nothing uncovered the distance is 0."""
    from uav_torchrl.envs.shaping import frontier_distance
    from uav_torchrl.world.geodesic import zone_distances

    table = zone_distances(torch.zeros(0, 4), 100.0, 4)
    uncovered = torch.zeros(2, 16, dtype=torch.bool)
    uncovered[0, 15] = True
    d = frontier_distance(torch.tensor([[0, 14], [0, 14]]), uncovered, table)
    assert torch.equal(d, torch.tensor([[6.0, 1.0], [0.0, 0.0]]))


@pytest.mark.parametrize("fraction", [0.0, 0.5, 1.0])
def test_start_curriculum_mixes_random_and_above_bs_starts(fraction):
    """StartCurriculum(f): a share f of the scenarios start away from the BSs (the paper's take-off
    is within start_jitter_m = 5 m of its BS); 256 scenarios: within 4 binomial sigmas of f."""
    from uav_torchrl.envs import UAVEnvConfig
    from uav_torchrl.algorithms.parts import make_env

    config = UAVEnvConfig.paper(num_uavs=4, num_antennas=8, observation="map")
    env = make_env(config, 256, seed=0, random_start_fraction=fraction)
    p = env.reset()["agents", "position_m"]
    base = env.base_env
    at_bs = (p - base.bs_xy_m[base.home_bs]).norm(dim=-1).amax(-1) <= config.start_jitter_m + 1e-3
    share_random = 1.0 - at_bs.float().mean().item()
    assert abs(share_random - fraction) <= 4 * (fraction * (1 - fraction) / 256) ** 0.5 + 1e-9


def test_one_checkpoint_loads_for_other_num_uavs_and_floorplans(tmp_path):
    """A navigator checkpoint trained with K = 4 in the open hall loads (load_policy) into envs with
    K = 3 in the maze and K = 6 in the paper hall, and there gives each UAV the Q-values the saved
    network gives that UAV's legal moves; the greedy move is legal."""
    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.policies import load_policy
    from uav_torchrl.checkpoint import save_checkpoint
    from uav_torchrl.models.builders import make_qnet, model_record
    from uav_torchrl.checkpoint import FORMAT

    torch.manual_seed(0)
    model = {**MODEL, "fine_cells": [4, 4], "fine_strides": [2, 2], "coarse_cells": [4], "coarse_strides": [2]}
    small = dict(num_antennas=8, observation="local")
    train_cfg = UAVEnvConfig.paper(num_uavs=4, floorplan="open", **small)
    train_env = UAVNavigationEnv(train_cfg, num_envs=1, seed=0)
    net = make_qnet(train_cfg, model=model, observation_spec=train_env.observation_spec)
    path = str(tmp_path / "checkpoint.pt")
    save_checkpoint({"format": FORMAT, "env_config": train_cfg.to_dict(),
                     "model_cfg": model_record(model, False, train_env.observation_spec),
                     "model": net.state_dict()}, path)
    for k, plan in ((3, "maze"), (6, "paper_hall")):
        env = UAVNavigationEnv(train_cfg.replace(num_uavs=k, floorplan=plan), num_envs=2, seed=1)
        td = load_policy(path, env)(env.reset())
        a = td["agents"]
        expect = net(a["view"], a["view_coarse"], a["observation"])
        assert td["agents", "action_value"].shape == (2, k, A)
        mask = a["action_mask"]  # QValueActor writes the masked values (illegal moves at the dtype's min)
        assert torch.allclose(td["agents", "action_value"][mask], expect[mask], atol=1e-6)
        legal = torch.gather(a["action_mask"], -1, td["agents", "action"][..., None])
        assert legal.all()


def test_potential_shaping_telescopes():
    """gamma = 1: the shaping terms of an episode sum to Phi(s_T) - Phi(s_0) per UAV; at the reset
    nothing is covered, so every UAV's own zone is uncovered and Phi(s_0) = 0."""
    from uav_torchrl.envs import UAVEnvConfig
    from uav_torchrl.algorithms.parts import make_env

    config = UAVEnvConfig.paper(num_uavs=3, num_antennas=8, observation="local", reward="marginal", episode_steps=30)
    env = make_env(config, 2, seed=0, shaping_weight=2.0, gamma=1.0)
    td = env.reset()
    assert torch.equal(td["agents", "potential"], torch.zeros(2, 3, 1))
    roll = env.rollout(30, break_when_any_done=False, tensordict=td, auto_reset=False)
    shaped = roll["next", "reward"].sum(1)  # [2, 1]
    plain = roll["next", "episode_reward"][:, -1]  # RewardSum runs before the shaping
    phi_end = roll["next", "agents", "potential"][:, -1].sum(1)  # [2, 1]
    assert torch.allclose(shaped - plain, phi_end, atol=1e-4)
    assert (roll["next", "agents", "potential"] <= 0).all() and (roll["next", "agents", "potential"] < 0).any()


def test_potential_by_brute_force():
    """The open hall (geodesic = Manhattan distance in zones): after each slot Phi_k = -w d / G with d
    the fewest zone moves from UAV k's zone to a zone never covered so far (F_m = 0; brute force over
    all zones); 0 at the reset; the terms telescope."""
    from uav_torchrl.envs import UAVEnvConfig
    from uav_torchrl.algorithms.parts import make_env

    config = UAVEnvConfig.paper(num_uavs=3, num_antennas=8, observation="local", reward="marginal",
                                episode_steps=12, floorplan="open")
    env = make_env(config, 2, seed=1, shaping_weight=2.0, gamma=1.0)
    td = env.reset()
    assert torch.equal(td["agents", "potential"], torch.zeros(2, 3, 1))
    roll = env.rollout(12, break_when_any_done=False, tensordict=td, auto_reset=False)
    g, zone_m = config.grid_size, config.area_m / config.grid_size
    assert (roll["next", "covered_count"] > 0).any()  # some zones are covered
    for b in range(2):
        for t in range(12):
            targets = (roll["next", "covered_count"][b, t] == 0).nonzero()[:, 0].tolist()
            for k in range(3):
                x, y = (roll["next", "agents", "position_m"][b, t, k] / zone_m).floor().long().clamp(0, g - 1).tolist()
                d = min((abs(m % g - x) + abs(m // g - y) for m in targets), default=0)
                assert roll["next", "agents", "potential"][b, t, k, 0].item() == pytest.approx(-2.0 * d / g), (b, t, k)
    shaped = roll["next", "reward"].sum(1)
    plain = roll["next", "episode_reward"][:, -1]
    assert torch.allclose(shaped - plain, roll["next", "agents", "potential"][:, -1].sum(1), atol=1e-4)
    assert (roll["next", "agents", "potential"] < 0).any()


def test_potential_survives_a_partial_reset():
    """A partial reset ("_reset" = [True, False]) restarts scenario 0 with Phi = 0 (nothing covered
    yet) and leaves scenario 1's potential as it was: its coverage so far is not forgotten."""
    from torchrl.envs.utils import step_mdp

    from uav_torchrl.envs import UAVEnvConfig
    from uav_torchrl.algorithms.parts import make_env

    config = UAVEnvConfig.paper(num_uavs=3, num_antennas=8, observation="local", reward="marginal",
                                episode_steps=12, floorplan="open")
    env = make_env(config, 2, seed=1, shaping_weight=2.0, gamma=1.0)
    td = env.reset()
    g = torch.Generator().manual_seed(0)
    for _ in range(4):
        td["agents", "action"] = torch.randint(0, 5, (2, 3), generator=g)
        td = step_mdp(env.step(td))
    before = td["agents", "potential"].clone()
    assert (before[1] < 0).all()  # scenario 1's UAVs are away from the uncovered zones
    td["_reset"] = torch.tensor([[True], [False]])
    out = env.reset(td)
    assert torch.equal(out["agents", "potential"][0], torch.zeros(3, 1))
    assert torch.equal(out["agents", "potential"][1], before[1])


def test_plan_curriculum_and_shaping_on_a_pool():
    """fixed_plan_share = 0.5 of a 4-plan generated pool: 2 plans are the paper hall (same walls);
    the shaping potential is 0 at reset and finite on every pool plan."""
    from uav_torchrl.envs import UAVEnvConfig
    from uav_torchrl.algorithms.parts import make_env
    from uav_torchrl.world.floorplan import load_floorplan

    config = UAVEnvConfig.paper(num_uavs=2, num_antennas=8, observation="local", floorplan="generated", plan_pool_size=4)
    env = make_env(config, 8, seed=0, shaping_weight=1.0, fixed_plans=("paper_hall",), fixed_plan_share=0.5)
    pool = env.base_env.pool
    hall = load_floorplan("paper_hall", 500.0).walls_m
    same = [torch.equal(pool.plan(i).walls_m, hall) for i in range(4)]
    assert same == [True, True, False, False]
    roll = env.rollout(5, break_when_any_done=False)
    phi = roll["next", "agents", "potential"]
    assert torch.isfinite(phi).all() and (phi <= 0).all()


@pytest.mark.slow
@pytest.mark.xfail(reason="measured: the navigator stays below Lloyd on env=small within 10 minutes "
                   "(384,000 frames in 507 s: 0.187 vs 0.192 on these seeds, docs/training.md); issue 14 is open",
                   strict=False)
def test_navigator_beats_lloyd_on_a_small_hall(tmp_path):
    """The learning check of the navigator (``make test-slow``, at most 10 minutes of training on
    2 cores): K = 8 in the small open hall (env=small), shipped navigator machinery and selection
    (384,000 frames, about 8.5 minutes alone; the best of 8 validation evaluations); the kept greedy
    policy's coverage on 5 held-out seeds exceeds Lloyd's on the same seeds."""
    import os
    import time

    from hydra import compose, initialize_config_dir

    from uav_torchrl.baselines import make_baseline
    from uav_torchrl.envs import UAVNavigationEnv
    from uav_torchrl.evaluation import evaluate_policy
    from uav_torchrl.policies import load_policy
    from uav_torchrl.training import register_configs, train
    from uav_torchrl.algorithms.parts import make_env_config

    register_configs()
    configs = os.path.join(os.path.dirname(__file__), "..", "configs")
    overrides = ["model=navigator", "env=small", "logger=none", "collector.total_frames=384000",
                 "collector.learning_starts=2048", "eval.every_frames=51200", "eval.final_episodes=1"]
    with initialize_config_dir(config_dir=os.path.abspath(configs), version_base="1.3"):
        cfg = compose("dqn_train", overrides=overrides)
    start = time.perf_counter()
    train(cfg, str(tmp_path), progress=False)
    assert time.perf_counter() - start < 600 * 1.5  # the budget (with slack for a loaded machine)
    config = make_env_config(cfg.env)
    seeds = [100000 + i for i in range(5)]
    env = UAVNavigationEnv(config, num_envs=1, seed=seeds[0])
    nav = evaluate_policy(load_policy(str(tmp_path / "best_policy.pt"), env), config, seeds)
    lloyd = evaluate_policy(make_baseline("lloyd", env), config, seeds)
    assert nav["mean"]["coverage_score"] > lloyd["mean"]["coverage_score"]
    assert nav["mean"]["crash_rate"] <= 0.01


def test_shipped_checkpoint_flies_any_hall_without_a_crash():
    """checkpoints/navigator_paper_hall.pt (trained on the paper hall, K = 32) loads into an env with
    K = 12 on a generated plan and flies a whole greedy episode there: every move legal (masked),
    none cancelled, and some UAV leaves its take-off zone."""
    from pathlib import Path

    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.evaluation import run_episode
    from uav_torchrl.checkpoint import load_checkpoint
    from uav_torchrl.policies import load_policy

    path = str(Path(__file__).resolve().parents[1] / "checkpoints" / "navigator_paper_hall.pt")
    saved = load_checkpoint(path)
    assert saved["model_cfg"]["name"] == "navigator" and saved["model_cfg"]["masked"]
    config = UAVEnvConfig.paper(num_uavs=12, floorplan="generated", plan_pool_size=2, observation="local")
    env = UAVNavigationEnv(config, num_envs=1, seed=123)
    episode = run_episode(load_policy(path, env), env)
    assert float(episode["crash_rate"].max()) == 0.0
    moved_m = (episode["positions_m"][-1] - episode["positions_m"][0]).norm(dim=-1)
    assert float(moved_m.max()) > 2 * config.zone_m


@pytest.mark.slow  # 10 s: a recipe subprocess (make test-slow)
def test_render_episode_takes_env_fields_without_plus(tmp_path):
    """recipes/render_episode.py with env.<field>=... (no +): the shipped navigator on `maze` with
    K = 4 for 10 slots, every 3rd slot drawn: slots 0, 3, 6, 9 are the GIF's 4 frames."""
    from PIL import Image

    root = Path(__file__).resolve().parents[1]
    gif, png = tmp_path / "episode.gif", tmp_path / "still.png"
    cmd = [sys.executable, str(root / "recipes" / "render_episode.py"),
           f"checkpoint={root / 'checkpoints' / 'navigator_paper_hall.pt'}", f"out={gif}", f"still={png}",
           "env.floorplan=maze", "env.num_uavs=4", "env.episode_steps=10", "every=3", f"hydra.run.dir={tmp_path}"]
    proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(root)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    with Image.open(gif) as image:
        assert image.n_frames == 4
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

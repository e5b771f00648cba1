"""DRL-EC3: the continuous action mode, the drl_ec3 reward and a smoke training run.

Every assertion is against a hand computation or a geometric fact, not the code's own output.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from conftest import random_continuous_moves
from hypothesis import strategies as st

from uav_torchrl.envs import UAVNavigationEnv

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
_ENVS: dict[str, UAVNavigationEnv] = {}


def continuous_env(floorplan: str) -> UAVNavigationEnv:
    """One cached env per floor plan (building the coverage table is the slow part)."""
    if floorplan not in _ENVS:
        _ENVS[floorplan] = UAVNavigationEnv(
            num_envs=8, num_uavs=6, num_antennas=4, floorplan=floorplan, action_mode="continuous",
            start="random", speed_kmh=72.0, episode_steps=1000, seed=0,  # 20 m moves: > a zone (15.6 m)
        )
    return _ENVS[floorplan]


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(floorplan=st.sampled_from(["paper_hall", "maze"]), seed=st.integers(0, 2**31 - 1))
def test_continuous_moves_never_cross_walls(floorplan, seed):
    # never through a wall, never outside the hall (checked in random_continuous_moves); either the
    # full commanded displacement (by hand: fraction * step * (cos, sin)) or no move
    for before, target, after, blocked, td in random_continuous_moves(continuous_env(floorplan), seed):
        moved = torch.isclose(after, target, atol=1e-3).all(-1)
        stayed = torch.isclose(after, before, atol=1e-6).all(-1)
        assert (moved | stayed).all()
        # a cancelled move is one whose segment leaves the hall or touches a wall
        assert torch.equal(td["agents", "crashed"], blocked)
        assert stayed[blocked].all()


def test_random_continuous_actions_do_hit_walls():
    """The property above is not vacuous: in the maze, random 20 m moves are often cancelled."""
    env = continuous_env("maze")
    env.set_seed(1)
    gen = torch.Generator().manual_seed(1)
    td = env.reset()
    crashes = 0
    for _ in range(30):
        u = torch.rand(8, 6, 2, generator=gen)
        td["agents", "action"] = torch.stack([(2 * u[..., 0] - 1) * math.pi, u[..., 1]], -1)
        td = env.step(td)["next"]
        crashes += int(td["agents", "crashed"].sum())
    assert crashes > 20


def test_drl_ec3_reward_hand_computed():
    """4 zones of 50 m (centres (25,25) (75,25) (25,75) (75,75)), R_c = 30 m, 40 m moves, no link gate.

    r_t = f_t * sum_k dc_t^k / sum_i de_t^i, dc = 1 for a zone covered in slot t, de = 0.1 + flown / 40.
    slot 1: UAV0 at (5,25) flies west 40 m -> leaves the hall: cancelled, crash, energy 0.1;
            UAV1 at (50,75) flies east 0.5 x 40 = 20 m -> (70,75), energy 0.1 + 0.5 = 0.6.
            covered: zone 0 (UAV0, 20 m) and zone 3 (UAV1, 5 m): sum dc = 2; F = [1,0,0,1];
            Jain = 4/(4*2) = 1/2; team = 1/2 * 2 / 0.7 - 0.5 (one crash, penalty 0.5), for both UAVs.
    slot 2: UAV0 hovers; UAV1 flies south 40 m -> (70,35): covers zone 1 (11.2 m), not zone 3 (40.3 m).
            sum dc = 2 (zones 0, 1); F = [2,1,0,1], r = F/2 = [1, .5, 0, .5]; Jain = 2^2 / (4 * 1.5) = 2/3;
            energy 0.1 + 1.1 = 1.2; team = 2/3 * 2 / 1.2 = 10/9.
    """
    env = UAVNavigationEnv(
        num_envs=1, num_uavs=2, num_antennas=4, area_m=100.0, grid_size=2, floorplan="open",
        coverage_range_m=30.0, sinr_threshold_db=-200.0, speed_kmh=144.0, action_mode="continuous",
        reward="drl_ec3", ec3_hover_energy=0.1, ec3_border_penalty=0.5, seed=0,
    )
    assert env.config.step_length_m == pytest.approx(40.0)
    td = env.reset()
    env._state["position_m"] = torch.tensor([[[5.0, 25.0], [50.0, 75.0]]])
    td["agents", "action"] = torch.tensor([[[math.pi, 1.0], [0.0, 0.5]]])
    nxt = env.step(td)["next"]
    assert nxt["agents", "crashed"].tolist() == [[True, False]]
    torch.testing.assert_close(nxt["agents", "position_m"], torch.tensor([[[5.0, 25.0], [70.0, 75.0]]]))
    torch.testing.assert_close(nxt["fairness"], torch.tensor([[0.5]]))
    torch.testing.assert_close(nxt["coverage"], torch.tensor([[0.5]]))
    torch.testing.assert_close(nxt["agents", "reward"].flatten(), torch.tensor([10 / 7 - 0.5, 10 / 7 - 0.5]))
    torch.testing.assert_close(nxt["reward"], torch.tensor([[2 * (10 / 7 - 0.5)]]))

    nxt["agents", "action"] = torch.tensor([[[0.3, 0.0], [-math.pi / 2, 1.0]]])
    nxt = env.step(nxt)["next"]
    torch.testing.assert_close(nxt["agents", "position_m"], torch.tensor([[[5.0, 25.0], [70.0, 35.0]]]))
    torch.testing.assert_close(nxt["fairness"], torch.tensor([[2 / 3]]))
    torch.testing.assert_close(nxt["coverage_score"], torch.tensor([[0.5]]))
    torch.testing.assert_close(nxt["agents", "reward"].flatten(), torch.tensor([10 / 9, 10 / 9]))


def test_actor_maps_tanh_onto_the_action_bounds():
    """head "angle": saturated pre-activations give the corners of the box: (+-pi, 0 or 1)."""
    from uav_torchrl.models.ec3 import Ec3Actor, joint_displacement

    actor = Ec3Actor(num_uavs=3, head="angle")
    with torch.no_grad():
        last = actor.net[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([50.0, -50.0, -50.0, 50.0, 0.0, 0.0]))
    out = actor(torch.zeros(4 * 3))
    torch.testing.assert_close(out, torch.tensor([[math.pi, 0.0], [-math.pi, 1.0], [0.0, 0.5]]))
    # the critic's action features: displacement in units of a full move
    torch.testing.assert_close(joint_displacement(out), torch.tensor([0.0, 0.0, -1.0, 0.0, 0.5, 0.0]), atol=1e-6, rtol=0)


def test_vector_head_by_hand():
    """head "vector": per UAV (a, b, g) -> (atan2(b, a), (tanh(g) + 1) / 2)."""
    from uav_torchrl.models.ec3 import Ec3Actor

    actor = Ec3Actor(num_uavs=3, state_features=5)
    with torch.no_grad():
        last = actor.net[-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([1.0, 1.0, 50.0, -1.0, 0.0, -50.0, 0.0, -2.0, 0.0]))
    out = actor(torch.zeros(2, 5))
    want = torch.tensor([[math.pi / 4, 1.0], [math.pi, 0.0], [-math.pi / 2, 0.5]])
    torch.testing.assert_close(out, want.expand(2, 3, 2))
    # the fraction's part of the last layer starts small (initial fraction ~ 1/2), the heading's does not
    fresh = Ec3Actor(num_uavs=3, state_features=5).net[-1].weight.reshape(3, 3, -1)
    assert fresh[:, 2].abs().max() <= 3e-3 and fresh[:, :2].abs().max() > 3e-3


def test_smoke_training_run(tmp_path):
    from hydra import compose, initialize_config_dir

    from uav_torchrl.policies import load_drl_ec3_policy
    from uav_torchrl.training import train
    from uav_torchrl.training import register_configs
    from uav_torchrl.checkpoint import load_checkpoint

    register_configs()
    overrides = [
        "logger=none", "num_threads=1", "collector.num_envs=8", "collector.frames_per_batch=64",
        "collector.total_frames=512", "collector.learning_starts=128", "optim.num_updates=4",
        "buffer.batch_size=64", "eval.every_frames=100000", "eval.final_episodes=1", "env.episode_steps=20",
        "loss.tau=0.05",
    ]
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose(config_name="ddpg_ec3_train", overrides=overrides)
    metrics = train(cfg, str(tmp_path), progress=False)
    assert metrics["updates"] == 4 * (512 - 128) // 64 + 4  # updates from the batch that reaches 128 frames on
    assert math.isfinite(metrics["coverage_score"]) and 0 <= metrics["coverage_score"] <= 1
    for name in ("config.yaml", "checkpoint.pt", "metrics.json", "learning_curve.png"):
        assert (tmp_path / name).is_file()
    ckpt = load_checkpoint(str(tmp_path / "checkpoint.pt"))
    losses = ckpt["history"]["loss"]
    assert losses and all(math.isfinite(h["loss_value"]) and math.isfinite(h["loss_actor"]) for h in losses)
    # the targets start as copies of the online networks and move only towards them: a target
    # that differs from its online network proves the online network moved
    state = ckpt["loss"]
    for net in ("actor", "value"):
        online = {k: v for k, v in state.items() if k.startswith(f"{net}_network_params")}
        assert online
        moved = [not torch.equal(v, state["target_" + k]) for k, v in online.items()]
        assert all(moved), net
    # the deterministic actor of the checkpoint acts within the bounds
    env = UAVNavigationEnv(**ckpt["env_config"], num_envs=3, seed=5)
    policy = load_drl_ec3_policy(str(tmp_path / "checkpoint.pt"), env)
    action = policy(env.reset())["agents", "action"]
    assert action.shape == (3, 7, 2)
    assert (action[..., 0].abs() <= math.pi).all() and ((action[..., 1] >= 0) & (action[..., 1] <= 1)).all()
    with pytest.raises(ValueError, match="num_uavs"):
        load_drl_ec3_policy(str(tmp_path / "checkpoint.pt"), UAVNavigationEnv(**{**ckpt["env_config"], "num_uavs": 3}))


def test_ddpg_update_by_hand():
    """One DRL-EC3 update as the train loop does it: the critic loss is (Q(s, a) - y)^2 with
    y = r + gamma (1 - done) Q_target(s', mu_target(s')) from the *target* networks (made to differ
    from the online ones here, so using the online ones would fail); the actor loss is
    -Q(s, mu(s)); after the Adam steps each target equals (1 - tau) target + tau online."""
    import copy

    from tensordict import TensorDict
    from torchrl.objectives import DDPGLoss, SoftUpdate

    from uav_torchrl.models.ec3 import make_ec3_actor, make_ec3_critic
    from uav_torchrl.algorithms.ddpg import REWARD_KEY
    from uav_torchrl.envs import UAVEnvConfig

    torch.manual_seed(0)
    config = UAVEnvConfig.paper(num_uavs=3, action_mode="continuous", reward="drl_ec3")
    actor, critic = make_ec3_actor(config, (16, 8)), make_ec3_critic(config, (16, 8))
    loss = DDPGLoss(actor, critic, loss_function="l2", delay_actor=True, delay_value=True)
    loss.set_keys(reward=REWARD_KEY)
    gamma, tau, B, K = 0.9, 0.05, 6, 3
    loss.make_value_estimator(gamma=gamma)
    with torch.no_grad():  # targets != online networks
        for params in (loss.target_actor_network_params, loss.target_value_network_params):
            for p in params.values(True, True):
                p.add_(0.1 * torch.randn_like(p))
    done = torch.tensor([[False], [True], [False], [False], [True], [False]])
    batch = TensorDict({
        "state": torch.rand(B, 4 * K),
        "agents": TensorDict({"action": torch.rand(B, K, 2) * torch.tensor([2 * math.pi, 1.0]) - torch.tensor([math.pi, 0.0])}, [B, K]),
        "next": TensorDict({"state": torch.rand(B, 4 * K), REWARD_KEY: torch.rand(B, 1), "done": done,
                            "terminated": done.clone()}, [B]),
    }, [B])

    def with_params(module, params):
        twin = copy.deepcopy(module)
        params.to_module(twin)
        return twin

    with torch.no_grad():
        actor_t = with_params(actor, loss.target_actor_network_params)
        critic_t = with_params(critic, loss.target_value_network_params)
        critic_o, actor_o = with_params(critic, loss.value_network_params), with_params(actor, loss.actor_network_params)
        nxt = actor_t(TensorDict({"state": batch["next", "state"]}, [B]))
        y = batch["next", REWARD_KEY] + gamma * (~done).float() * critic_t(nxt)["state_action_value"]
        q = critic_o(batch.select("state", ("agents", "action")).clone())["state_action_value"]
        mu = actor_o(TensorDict({"state": batch["state"]}, [B]))
        q_mu = critic_o(mu)["state_action_value"]
    out = loss(batch.clone())
    torch.testing.assert_close(out["loss_value"], (q - y).square().mean(), rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(out["loss_actor"], -q_mu.mean(), rtol=1e-5, atol=1e-6)

    updater = SoftUpdate(loss, tau=tau)
    optims = [torch.optim.Adam(loss.actor_network_params.flatten_keys().values(), lr=1e-2),
              torch.optim.Adam(loss.value_network_params.flatten_keys().values(), lr=1e-2)]
    before = {"actor": loss.target_actor_network_params.clone(), "value": loss.target_value_network_params.clone()}
    for o in optims:
        o.zero_grad()
    out["loss_value"].backward()
    out["loss_actor"].backward()
    for o in optims:
        o.step()
    updater.step()
    for name, online, target in (("actor", loss.actor_network_params, loss.target_actor_network_params),
                                 ("value", loss.value_network_params, loss.target_value_network_params)):
        moved = 0
        for key, t_after in target.items(True, True):
            expected = (1 - tau) * before[name][key] + tau * online[key].detach()
            torch.testing.assert_close(t_after.detach(), expected, rtol=1e-6, atol=1e-7)
            moved += not torch.equal(t_after, before[name][key])
        assert moved > 0, name


def test_reward_scale_contacts_explain_the_penalty_exactly():
    """uav_torchrl.ddpg.reward_scale: with the same seed (same random moves, same fading) the mean
    slot reward with penalty p is the penalty-free one minus p x the contacts per slot, which is
    what lets docs/drl_ec3.md compare the penalty with the coverage term."""
    from uav_torchrl.ddpg.reward_scale import random_episode, scenarios

    hall = scenarios()["paper hall"].replace(episode_steps=20)
    free = random_episode(hall.replace(ec3_border_penalty=0.0), num_envs=2, seed=3)
    paid = random_episode(hall.replace(ec3_border_penalty=0.5), num_envs=2, seed=3)
    assert free["contacts"] == paid["contacts"] > 0  # the walls are hit (clip: the move is cut short)
    assert paid["reward"] == pytest.approx(free["reward"] - 0.5 * free["contacts"], rel=1e-5)
    assert 0 < free["reward"] < 1  # the hall's coverage term is small (docs/drl_ec3.md: ~0.02 per slot)

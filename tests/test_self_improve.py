"""The self-improvement learner (uav_torchrl/algorithms/self_improve.py), its parts tested directly."""

from __future__ import annotations

import copy

import pytest
import torch
from hydra import compose, initialize_config_dir
from pathlib import Path

from uav_torchrl.algorithms import ALGORITHMS
from uav_torchrl.algorithms.self_improve import SelfImprove, value_loss, winner_losses

validate = SelfImprove.validate

TINY = ["model=team", "loss=self_improve", "collector.num_envs=2", "collector.total_frames=160", "env.num_uavs=16",
        "env.num_antennas=16", "env.episode_steps=40", "model.dim=16", "model.conv_channels=4", "model.cell_stride=4",
        "loss.candidates=4", "loss.minibatch_size=4", "loss.updates_per_batch=2", "env.floorplan=generated",
        "env.plan_pool_size=4", "curriculum.fixed_plan_share=0.25", "logger=none"]


def _cfg(*overrides):
    from uav_torchrl.training import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "configs"), version_base="1.3"):
        return compose("dqn_train", overrides=[*TINY, *overrides])


def test_registered_and_bad_configs_fail_in_one_line():
    assert ALGORITHMS["self_improve"] == "uav_torchrl.algorithms.self_improve:SelfImprove"
    for override, match in (("loss.candidates=1", "at least 2"), ("loss.temperature=0", "temperature"),
                            ("loss.minibatch_size=0", "minibatch_size"), ("model.name=navigator", "model=team"),
                            ("loss.listwise=sum", "listwise"), ("loss.nll_on=some", "nll_on")):
        with pytest.raises(ValueError, match=match):
            validate(_cfg(override))


def test_pick_winner_keeps_the_greedy_candidate_within_the_margin():
    from uav_torchrl.algorithms.self_improve import pick_winner

    scores = torch.tensor([[0.30, 0.301, 0.2], [0.30, 0.29, 0.31], [0.30, 0.30, 0.30]])
    assert pick_winner(scores, 0.005).tolist() == [0, 2, 0]
    assert pick_winner(scores, 0.0).tolist() == [1, 2, 0]


def test_collect_plays_the_winners_and_learn_puts_a_winner_first(tmp_path):
    learner = SelfImprove(_cfg("loss.temperature=1.0"), str(tmp_path))  # distinct candidates
    data, frames = learner.collect()
    assert frames == 2 * 40 and data.batch_size == (2 * 4,)  # 2 scenarios x 4 decisions
    scores, winner = data["scores"], data["winner"]
    assert torch.equal(scores.gather(1, winner[:, None])[:, 0], scores.amax(-1))  # margin 0: the best scored
    metrics = learner.learn(data, None)
    assert set(metrics) == {"train/winner_nll", "train/listwise", "train/search_gain", "train/winner_is_greedy",
                            "train/episode_coverage_score"}
    assert metrics["train/search_gain"] >= 0.0
    # trained on one decision whose winner is not the greedy candidate, the decoding comes to prefer it
    one = data[:1].clone()
    one["winner"] = torch.ones(1, dtype=torch.long)
    actor = learner.actor
    opt = torch.optim.Adam(actor.parameters(), lr=3e-3)
    with torch.no_grad():
        before_nll, before_list = winner_losses(actor, one)
    for _ in range(30):
        nll, listwise = winner_losses(actor, one)
        opt.zero_grad()
        (nll + listwise).backward()
        opt.step()
    with torch.no_grad():
        after_nll, after_list = winner_losses(actor, one)
    assert after_nll < before_nll - 0.1 and after_list < before_list - 0.1  # the winner rose among them
    with torch.no_grad():  # over joint log-probabilities (sums over K = 16 UAVs) the softmax is sharper
        _, joint_list = winner_losses(actor, one, "joint")
    assert joint_list < after_list
    one["winner"] = torch.zeros(1, dtype=torch.long)  # the greedy candidate won: nothing changed, nothing to learn
    with torch.no_grad():
        assert float(winner_losses(actor, one, nll_on="changed")[0]) == 0.0
    state = copy.deepcopy(learner.state())  # as a checkpoint holds it: not the live tensors
    trained = {k: v.clone() for k, v in actor.state_dict().items()}
    for p in actor.parameters():  # restore puts the saved network back
        p.data.zero_()
    learner.restore(state)
    assert all(torch.equal(actor.state_dict()[k], v) for k, v in trained.items())
    learner.close()


def test_the_runner_trains_it_and_its_checkpoint_has_fresh_weights(tmp_path):
    from uav_torchrl.models.team import fresh_team_actor, team_settings
    from uav_torchrl.policies import load_policy
    from uav_torchrl.training import load_checkpoint, train
    from uav_torchrl.envs import UAVNavigationEnv

    cfg = _cfg("collector.frames_per_batch=80", "collector.total_frames=80", "eval.every_frames=80", "eval.num_seeds=1",
               "eval.final_episodes=1", "checkpoint.every_frames=80", "seed=5")
    train(cfg, str(tmp_path))
    ckpt = load_checkpoint(str(tmp_path / "checkpoint.pt"))
    assert ckpt["model_cfg"]["init_seed"] == 5
    env = UAVNavigationEnv(UAVNavigationEnv(seed=0).config.replace(num_uavs=16, num_antennas=16), seed=0)
    fresh = load_policy(str(tmp_path / "checkpoint.pt"), env, weights="fresh").goal_policy.state_dict()
    init = fresh_team_actor(team_settings(ckpt["model_cfg"]), 5).state_dict()
    assert all(torch.equal(fresh[k], init[k]) for k in init)
    trained = ckpt["model"]
    assert any(not torch.equal(trained[k], init[k]) for k in init)  # the updates moved the weights


def test_the_trust_region_starts_at_zero_and_holds_the_decoder_near_its_start(tmp_path):
    """loss.anchor_coef: the reference is the fresh decoder, so the penalty is 0 before any update;
    trained on one winner, a strong anchor keeps the candidates' log-probabilities nearer the start."""
    from uav_torchrl.algorithms.self_improve import candidate_log_probs

    learner = SelfImprove(_cfg("loss.temperature=1.0", "loss.anchor_coef=1.0"), str(tmp_path))
    data, _ = learner.collect()
    one = data[:1].clone()
    one["winner"] = torch.ones(1, dtype=torch.long)
    with torch.no_grad():
        start = candidate_log_probs(learner.anchor, one)
        assert torch.equal(candidate_log_probs(learner.actor, one), start)
    drift = {}
    for coef in (0.0, 10.0):
        actor = copy.deepcopy(learner.actor)
        opt = torch.optim.Adam(actor.parameters(), lr=3e-3)
        for _ in range(20):
            per_uav = candidate_log_probs(actor, one)
            nll, _ = winner_losses(actor, one, per_uav=per_uav)
            (nll + coef * (per_uav - start).square().mean()).backward()
            opt.step()
            opt.zero_grad()
        with torch.no_grad():
            drift[coef] = float((candidate_log_probs(actor, one) - start).square().mean())
    assert drift[10.0] < 0.5 * drift[0.0]
    learner.close()


def test_the_value_of_joint_plans_learns_from_the_rollouts_and_travels_in_the_checkpoint(tmp_path):
    """loss.value_updates > 0 with the actor's coefficients 0: only the value trains; its fit lowers
    its error on the samples it was fitted to; the checkpoint's plan value is what load_policy's search
    uses at a horizon (value="rate": none)."""
    from uav_torchrl.envs import UAVNavigationEnv
    from uav_torchrl.policies import load_policy
    from uav_torchrl.checkpoint import FORMAT, save_checkpoint

    for override, match in (("loss.value_updates=2 loss.continuation=greedy", "hold"), ("loss.value_lr=0", "value_lr"),
                            ("loss.value_horizon=0", "value_horizon")):
        with pytest.raises(ValueError, match=match):
            validate(_cfg(*override.split()))
    learner = SelfImprove(_cfg("loss.value_updates=200", "loss.nll_coef=0", "loss.rank_coef=0", "loss.value_horizon=1",
                               "loss.value_minibatch=8"), str(tmp_path))
    actor_before = {k: v.clone() for k, v in learner.actor.state_dict().items()}
    data, _ = learner.collect()
    samples = torch.cat(learner._samples)
    assert samples.batch_size[0] == 2 * 4 * (3 + 2 + 1)  # 2 scenarios x 4 candidates x the boundaries left

    groups = torch.cat([s.reshape(-1, 4) for s in learner._samples])

    def error():
        with torch.no_grad():
            return float(value_loss(learner.value, groups))

    before = error()
    metrics = learner.learn(data, None)
    assert error() < 0.5 * before
    assert {"train/value_rmse", "train/value_regret", "train/greedy_regret"} <= set(metrics)
    assert "train/winner_nll" not in metrics  # the actor is not trained
    assert all(torch.equal(learner.actor.state_dict()[k], v) for k, v in actor_before.items())
    state = learner.state()
    assert state["plan_value"]["hidden"] == 64
    path = str(tmp_path / "value.pt")
    save_checkpoint({"format": FORMAT, "model_cfg": learner.model_record, "env_config": {}, **state}, path)
    env = UAVNavigationEnv(learner.env_config.replace(floorplan="paper_hall"), seed=0)
    policy = load_policy(path, env, search=2, search_options={"horizon": 1})
    x = torch.rand(5, 5)
    assert torch.equal(policy.value(x), learner.value(x).detach())
    assert load_policy(path, env, search=2, search_options={"value": "rate"}).value is None
    with pytest.raises(ValueError, match="value="):
        load_policy(path, env, search=2, search_options={"value": "oracle"})
    learner.close()


def test_the_centred_value_loss_sees_only_differences_within_a_decision():
    """An error common to a decision's candidates costs nothing centred; the squared loss counts it."""
    from tensordict import TensorDict

    from uav_torchrl.search import PlanValue

    features = torch.tensor([[[0.5, 0.2, 0.4, 0.0, 0.0], [0.5, 0.2, 0.6, 0.0, 0.0]]])  # [1 group, 2 candidates]
    value = PlanValue()  # predicts the rates at the goals: 0.4, 0.6
    offset = TensorDict({"features": features, "rate": torch.tensor([[0.3, 0.5]])}, batch_size=[1, 2])
    assert float(value_loss(value, offset, "centred")) == pytest.approx(0.0, abs=1e-12)
    assert float(value_loss(value, offset, "squared")) == pytest.approx(0.05 ** 2)  # 0.1 x half the episode
    swapped = TensorDict({"features": features, "rate": torch.tensor([[0.6, 0.4]])}, batch_size=[1, 2])
    assert float(value_loss(value, swapped, "centred")) == pytest.approx(0.1 ** 2)  # errors -0.1 and +0.1 left

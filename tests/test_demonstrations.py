"""Learning from a planner's flights (training/demonstrations.py): DQfD's margin term by hand, the
mixed collector policy against the planner run alone, and the option's checks and resume."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from uav_torchrl.baselines import EvolutionaryPolicy, LloydPolicy
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.training import register_configs, train
from uav_torchrl.training.demonstrations import DEMO_KEY, DemoMixPolicy, large_margin_loss

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
register_configs()
TINY = [
    "env=small", "collector.num_envs=8", "collector.frames_per_batch=64", "collector.total_frames=320",
    "collector.learning_starts=64", "optim.num_updates=4", "buffer.size=1000", "buffer.batch_size=16",
    "eval.num_seeds=1", "eval.every_frames=100000", "eval.final_episodes=1", "logger=none",
    "checkpoint.every_frames=100000", "env.episode_steps=20", "model=navigator", "buffer.n_steps=3",
]


def cfg_for(*overrides: str):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose("dqn_train", overrides=[*TINY, *overrides])


def test_large_margin_loss_by_hand():
    q = torch.tensor([[[1.0, 3.0, 2.0], [5.0, 3.0, 2.0]]])  # [N=1, K=2, A=3]
    expert = torch.tensor([[0, 0]])
    # UAV 0: max(1, 3.8, 2.8) - 1 = 2.8; UAV 1: the expert's move leads by more than the margin: 0
    assert large_margin_loss(q, expert, 0.8).item() == pytest.approx((2.8 + 0.0) / 2)
    legal = torch.tensor([[[True, False, True], [True, True, True]]])  # move 1 of UAV 0 is illegal
    assert large_margin_loss(q, expert, 0.8, legal).item() == pytest.approx((1.8 + 0.0) / 2)
    # the gradient lowers the rival's value and raises the expert's
    q.requires_grad_(True)
    large_margin_loss(q, expert, 0.8).backward()
    assert q.grad[0, 0].tolist() == pytest.approx([-0.5, 0.5, 0.0])
    assert q.grad[0, 1].tolist() == pytest.approx([0.0, 0.0, 0.0])


def test_demo_rows_fly_the_planner_and_the_rest_the_policy():
    """Scenarios 0-1 of 4 get exactly the actions the GA gives when it flies them alone (same seed);
    scenarios 2-3 those of the other policy; the flag marks the first two."""
    config = UAVEnvConfig.paper().replace(num_uavs=6, grid_size=16, num_bs=2, episode_steps=12)
    env = UAVNavigationEnv(config, num_envs=4, seed=3)
    alone_env = UAVNavigationEnv(config, num_envs=4, seed=3)
    mixed = DemoMixPolicy(LloydPolicy(env), EvolutionaryPolicy(env, seed=7, generations=5), num_demo=2)
    alone, lloyd = EvolutionaryPolicy(alone_env, seed=7, generations=5), LloydPolicy(alone_env)
    td, ref = env.reset(), alone_env.reset()
    moved = False
    for _ in range(6):
        td = mixed(td)
        ga = alone(ref[:2].clone(False))["agents", "action"]
        assert torch.equal(td["agents", "action"][:2], ga)
        assert torch.equal(td["agents", "action"][2:], lloyd(ref.clone(False))["agents", "action"][2:])
        assert td[DEMO_KEY].tolist() == [True, True, False, False]
        moved |= bool((ga != 0).any())
        ref.set(("agents", "action"), td["agents", "action"])
        td, ref = env.step_and_maybe_reset(td)[1], alone_env.step_and_maybe_reset(ref)[1]
    assert moved  # the planner's moves were not all hovers


@pytest.mark.parametrize("override, message", [
    ("demo.policy=teleport", "demo.policy='teleport'"),
    ("demo.scenario_share=0.01", "demo.scenario_share=0.01"),
    ("demo.scenario_share=1.0", "demo.scenario_share=1.0"),
    ("demo.margin=-1", "demo.margin=-1"),
])
def test_bad_demo_config_is_a_one_line_error(tmp_path, override, message):
    with pytest.raises(ValueError, match=message.replace(".", r"\.").replace("(", r"\(")):
        train(cfg_for("demo.policy=evolutionary", override), str(tmp_path), progress=False)


def test_demo_run_resumes_exactly_and_the_margin_term_trains(tmp_path):
    """Stopped after 2 batches and resumed (the GA's plans and RNG are checkpointed): the same
    weights as the run left alone; and the margin term changes the weights (weight 0 differs)."""
    overrides = ("demo.policy=evolutionary",)
    train(cfg_for(*overrides), str(tmp_path / "full"), progress=False)
    train(cfg_for(*overrides), str(tmp_path / "part"), stop_after_batches=2, progress=False)
    train(cfg_for(*overrides, f"resume={tmp_path / 'part'}"), str(tmp_path / "part"), progress=False)
    train(cfg_for(*overrides, "demo.weight=0"), str(tmp_path / "td_only"), progress=False)
    a, b, c = (torch.load(tmp_path / d / "checkpoint.pt", weights_only=True) for d in ("full", "part", "td_only"))
    assert (a["frames"], a["updates"]) == (b["frames"], b["updates"]) == (320, 5 * 4)
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    assert any(not torch.equal(a["model"][k], c["model"][k]) for k in a["model"])

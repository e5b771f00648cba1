"""The one runner drives every learner the same way (training/runner.py): exact resume, a signal
before the first batch, collector.max_train_time_s, the checkpoint cadence, unread keys refused.

Each learner at a smoke test's size: the DQN family (dqn), MAPPO and DQN over goals (model=team) and
DDPG (DRL-EC3, its own config file). Signals are real (``os.kill``) from inside the process.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from uav_torchrl.training import register_configs, train
from uav_torchrl.training.config_keys import check_config_keys

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
register_configs()

TEAM = ["model=team", "env=small", "logger=csv", "collector.num_envs=2", "collector.frames_per_batch=40",
        "eval.num_seeds=1", "eval.final_episodes=1", "eval.every_frames=80", "checkpoint.every_frames=80",
        "model.dim=16", "model.conv_channels=4", "model.cell_stride=2", "env.episode_steps=20"]
LEARNERS = {  # name: (config file, overrides at smoke size, frames per batch)
    "dqn": ("dqn_train", ["env=small", "collector.num_envs=8", "collector.frames_per_batch=64",
                          "collector.learning_starts=64", "optim.num_updates=4", "buffer.size=1000",
                          "buffer.batch_size=16", "eval.num_seeds=1", "eval.every_frames=128", "eval.final_episodes=1",
                          "checkpoint.every_frames=128", "logger=csv", "env.episode_steps=20"], 64),
    "mappo": ("dqn_train", [*TEAM, "loss.minibatch_size=4", "loss.epochs=2"], 40),
    "goal_dqn": ("dqn_train", [*TEAM, "loss=goal_dqn", "loss.batch_size=4", "loss.updates_per_batch=2"], 40),
    # each batch one searched episode of the 2 scenarios (2 decisions each), the buffer one batch
    "self_improve": ("dqn_train", [*TEAM, "loss=self_improve", "loss.candidates=2", "loss.buffer_decisions=4",
                                   "loss.minibatch_size=2", "loss.updates_per_batch=2"], 40),
    # the same with the value of joint plans trained beside the network (its samples are in the checkpoint)
    "self_improve_value": ("dqn_train", [*TEAM, "loss=self_improve", "loss.candidates=2", "loss.buffer_decisions=4",
                                         "loss.minibatch_size=2", "loss.updates_per_batch=2", "loss.value_updates=3",
                                         "loss.value_minibatch=2", "loss.value_horizon=1"], 40),
    "drl_ec3": ("ddpg_ec3_train", ["logger=csv", "collector.num_envs=8", "collector.frames_per_batch=64",
                                   "collector.learning_starts=64", "optim.num_updates=2", "buffer.batch_size=32",
                                   "eval.every_frames=128", "checkpoint.every_frames=128", "eval.num_seeds=1",
                                   "eval.final_episodes=1", "env.episode_steps=20"], 64),
}
WEIGHTS = {"dqn": ["model", "loss", "optimizer"], "mappo": ["model", "critic", "optimizer"],
           "goal_dqn": ["model", "loss", "optimizer"], "drl_ec3": ["actor", "critic", "loss", "actor_optimizer"],
           "self_improve": ["model", "optimizer"],
           "self_improve_value": ["model", "optimizer", "plan_value", "value_optimizer", "value_buffer"]}


def cfg_of(name: str, *overrides: str):
    file, base, _ = LEARNERS[name]
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(file, overrides=[*base, *overrides])


def leaves(tree, prefix=""):
    if isinstance(tree, dict):
        return {k2: v2 for k, v in tree.items() for k2, v2 in leaves(v, f"{prefix}/{k}").items()}
    return {prefix: tree}


def assert_same_state(a: dict, b: dict, names: list[str]) -> None:
    for name in names:
        la, lb = leaves(a[name]), leaves(b[name])
        assert la.keys() == lb.keys()
        for k in la:
            same = torch.equal(la[k], lb[k]) if isinstance(la[k], torch.Tensor) else la[k] == lb[k]
            assert same, f"{name}{k}"


def kill_before_first_collect(learner_cls, sig):
    """Wrap learner_cls.collect so that its first call sends ``sig`` first (the signal lands while
    the batch is being collected: the runner stops after it)."""
    real = learner_cls.collect

    def collect(self):
        if not getattr(self, "_killed", False):
            self._killed = True
            os.kill(os.getpid(), sig)
        return real(self)

    return collect


@pytest.mark.parametrize("name", list(LEARNERS))
def test_resume_equals_uninterrupted(tmp_path, name):
    """Stopped after 2 batches and resumed from the path alone: the same weights, optimizer state,
    learning curves, metrics and CSV logs as the run left alone (4 batches)."""
    fpb = LEARNERS[name][2]
    total = f"collector.total_frames={4 * fpb}"
    full = train(cfg_of(name, total), str(tmp_path / "full"), progress=False)
    part = train(cfg_of(name, total), str(tmp_path / "part"), stop_after_batches=2, progress=False)
    assert part == {"interrupted": True, "frames": 2 * fpb}
    resumed = train(cfg_of(name, total, f"resume={tmp_path / 'part'}"), str(tmp_path / "part"), progress=False)
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)
    assert (a["frames"], a["updates"]) == (b["frames"], b["updates"]) and a["frames"] == 4 * fpb and a["updates"] > 0
    assert_same_state(a, b, WEIGHTS[name])
    assert a["history"] == b["history"] and [h["frames"] for h in a["history"]["eval"]] == [0, 2 * fpb, 4 * fpb]
    timing = ("train_time_s", "frames_per_s", "timers", "versions")
    strip = lambda m: json.dumps({k: v for k, v in m.items() if k not in timing}, sort_keys=True, default=str)  # noqa: E731
    assert strip(full) == strip(resumed)
    logs = lambda run: {str(f.relative_to(run)): f.read_text() for f in sorted(run.glob("*/scalars/train/*.csv"))  # noqa: E731
                        if "frames_per_s" not in f.name}
    assert logs(tmp_path / "full") == logs(tmp_path / "part") != {}


@pytest.mark.parametrize("name", list(LEARNERS))
def test_a_signal_before_the_first_batch_leaves_a_checkpoint_that_resumes(tmp_path, monkeypatch, name):
    """SIGTERM while the first batch is collected: that batch ends, a checkpoint is written, the run
    stops; resume=RUN then trains to the end like a run left alone."""
    from uav_torchrl.algorithms import learner_class

    fpb = LEARNERS[name][2]
    total = f"collector.total_frames={2 * fpb}"
    cls = learner_class(cfg_of(name).loss.name)
    monkeypatch.setattr(cls, "collect", kill_before_first_collect(cls, signal.SIGTERM))
    out = train(cfg_of(name, total), str(tmp_path / "run"), progress=False)
    assert out == {"interrupted": True, "frames": fpb, "signal": "SIGTERM"}
    assert torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)["frames"] == fpb
    monkeypatch.undo()
    done = train(cfg_of(name, total, f"resume={tmp_path / 'run'}"), str(tmp_path / "run"), progress=False)
    alone = train(cfg_of(name, total), str(tmp_path / "alone"), progress=False)
    assert done["frames"] == alone["frames"] == 2 * fpb
    assert done["coverage_score"] == pytest.approx(alone["coverage_score"], abs=1e-12)


def test_a_signal_during_set_up_checkpoints_at_frame_zero_and_resumes(tmp_path, monkeypatch):
    """SIGTERM during the frame-0 validation (before any batch): a checkpoint at 0 frames; resume=RUN
    starts at 0 and trains the whole budget."""
    import uav_torchrl.training.phases as P

    real = P.validate_and_select

    def validate(*args, **kwargs):
        if args[4] == 0:  # frames
            os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(P, "validate_and_select", validate)
    monkeypatch.setattr("uav_torchrl.training.runner.validate_and_select", validate)
    out = train(cfg_of("dqn", "collector.total_frames=128"), str(tmp_path), progress=False)
    assert out == {"interrupted": True, "frames": 0, "signal": "SIGTERM"}
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["frames"] == 0
    monkeypatch.undo()
    done = train(cfg_of("dqn", "collector.total_frames=128", f"resume={tmp_path}"), str(tmp_path), progress=False)
    assert done["frames"] == 128 and (tmp_path / "metrics.json").is_file()


@pytest.mark.parametrize("name", list(LEARNERS))
def test_time_budget_stops_after_a_batch_and_still_evaluates(tmp_path, name):
    """collector.max_train_time_s=0: the first batch, a checkpoint, then the final evaluation."""
    fpb = LEARNERS[name][2]
    metrics = train(cfg_of(name, f"collector.total_frames={4 * fpb}", "collector.max_train_time_s=0"), str(tmp_path),
                    progress=False)
    assert metrics["stopped_early"] is True and metrics["frames"] == fpb
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["frames"] == fpb
    assert json.loads((tmp_path / "metrics.json").read_text())["frames"] == fpb


def test_a_total_below_one_batch_is_refused(tmp_path):
    with pytest.raises(ValueError, match=r"collector.total_frames=20: less than one batch \(collector.frames_per_batch=40\)"):
        train(cfg_of("mappo", "collector.total_frames=20"), str(tmp_path / "run"), progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("name, key, reads", [
    ("mappo", "buffer.size", "loss, model"), ("mappo", "exploration.eps_init", "loss, model"),
    ("mappo", "optim.num_updates", "curriculum"), ("mappo", "compile", "warm_start"),
    ("goal_dqn", "shaping.weight", "loss, model"), ("goal_dqn", "collector.num_workers", "loss"),
    ("dqn", "warm_start.decisions", "buffer"),
])
def test_a_key_the_learner_does_not_read_is_refused(name, key, reads):
    with pytest.raises(ValueError) as err:
        check_config_keys(cfg_of(name), type(f"L_{name}", (), {"config_keys": _keys(name)}), [key])
    message = str(err.value)
    assert message.startswith(f"{key}: not read by loss=") and "\n" not in message
    assert all(r in message for r in reads.split(", "))


def _keys(name: str) -> tuple[str, ...]:
    from uav_torchrl.algorithms import learner_class

    return learner_class(cfg_of(name).loss.name).config_keys


def test_a_run_keeps_only_the_keys_its_learner_reads(tmp_path):
    """model=team's saved config has no buffer, exploration, shaping or compile; the DQN's has them."""
    import yaml

    train(cfg_of("mappo", "collector.total_frames=40"), str(tmp_path / "team"), progress=False)
    saved = yaml.safe_load((tmp_path / "team" / "config.yaml").read_text())
    assert not {"buffer", "exploration", "shaping", "compile"} & set(saved)
    assert set(saved["optim"]) == {"name", "lr", "max_grad_norm"} and "num_workers" not in saved["collector"]
    train(cfg_of("dqn", "collector.total_frames=128"), str(tmp_path / "dqn"), progress=False)
    saved = yaml.safe_load((tmp_path / "dqn" / "config.yaml").read_text())
    assert {"buffer", "exploration", "shaping", "compile"} <= set(saved) and "warm_start" not in saved


@pytest.mark.parametrize("name, override, message", [
    ("mappo", "loss.epochs=four", "loss: Value 'four' of type 'str' could not be converted to Integer"),
    ("goal_dqn", "+loss.epsilon=0.1", "loss: Key 'epsilon' not in loss"),
    ("dqn", "loss.loss_function=huber", "loss.loss_function='huber': allowed values are l2, l1, smooth_l1"),
    ("drl_ec3", "loss.gamma=high", "loss: Value 'high' of type 'str' could not be converted to Float"),
])
def test_a_bad_loss_setting_is_one_line(tmp_path, name, override, message):
    with pytest.raises(ValueError) as err:
        train(cfg_of(name, override), str(tmp_path / "run"), progress=False)
    assert str(err.value) == message and not (tmp_path / "run").exists()


def test_only_the_training_command_line_is_checked(tmp_path):
    """train(command_line=...) refuses an unread key given there; a caller's own settings (a figure
    recipe training a learner inside its own Hydra app) are not the learner's command line."""
    with pytest.raises(ValueError, match=r"^buffer.size: not read by loss=mappo"):
        train(cfg_of("mappo", "collector.total_frames=40"), str(tmp_path / "a"), progress=False,
              command_line=["model=team", "buffer.size=5"])
    assert not (tmp_path / "a").exists()

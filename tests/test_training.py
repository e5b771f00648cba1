"""The DQN pipeline: every loss trains, resume equals uninterrupted, bad input fails in one line."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import open_dict
from torchrl.objectives import SoftUpdate

from uav_torchrl.baselines import RandomPolicy
from uav_torchrl.envs import UAVNavigationEnv
from uav_torchrl.evaluation import evaluate_policy
from uav_torchrl.objectives import get_loss_entry
from uav_torchrl.algorithms.parts import (
    BUFFER_KEYS,
    make_buffer,
    make_collector,
    make_env,
    make_env_config,
    make_exploration,
    make_optimizer,
)
from uav_torchrl.policies import load_policy
from uav_torchrl.models.builders import make_actor, make_qnet
from uav_torchrl.objectives import make_loss
from uav_torchrl.training import register_configs, train

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
LOSSES = ["dqn", "double_dqn", "dueling_dqn", "vdn", "qmix"]
register_configs()


# A tiny run: 8 scenarios x 8 steps per batch, 4 updates of 16 samples per batch.
TINY = [
    "env=small", "collector.num_envs=8", "collector.frames_per_batch=64", "collector.total_frames=256",
    "collector.learning_starts=64", "optim.num_updates=4", "buffer.size=1000", "buffer.batch_size=16",
    "eval.num_seeds=1", "eval.every_frames=100000", "eval.final_episodes=1", "logger=none",
    "checkpoint.every_frames=100000", "env.episode_steps=20",
]


def cfg_for(*overrides: str):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose("dqn_train", overrides=[*TINY, *overrides])


def test_registry_and_configs_agree():
    # the DQN family, the team navigator's learners (MAPPO, DQN over goals) and DRL-EC3 (its own recipe's config)
    from uav_torchrl.algorithms import ALGORITHMS, learner_class

    assert sorted(ALGORITHMS) == sorted(LOSSES + ["mappo", "goal_dqn", "drl_ec3", "self_improve"])
    assert sorted(p.stem for p in Path(CONFIGS, "loss").glob("*.yaml")) == sorted(set(ALGORITHMS) - {"drl_ec3"})
    assert {learner_class(n).__name__ for n in LOSSES} == {"DQN"}
    assert (learner_class("mappo").__name__, learner_class("goal_dqn").__name__) == ("MAPPO", "GoalDQN")
    assert learner_class("self_improve").__name__ == "SelfImprove"


def test_env_overrides_without_plus():
    cfg = cfg_for("env.num_uavs=16", "env.reward=paper")
    config = make_env_config(cfg.env)
    assert (config.num_uavs, config.num_antennas, config.reward, config.observation) == (16, 32, "paper", "map")
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        paper = make_env_config(compose("dqn_train", overrides=["env=paper", "env.reward=paper"]).env)
    assert paper == make_env_config({})  # env=paper + the paper reward is exactly UAVEnvConfig.paper()


@pytest.mark.parametrize("loss_name", LOSSES)
@pytest.mark.parametrize("observation", ["map", "rss"])
def test_smoke_update_moves_parameters_and_priorities(loss_name, observation):
    """Collect a few hundred frames, run updates: finite loss, parameters move, priorities change."""
    torch.manual_seed(0)
    config = make_env_config({"num_uavs": 4, "num_antennas": 16, "floorplan": "open", "observation": observation,
                              "episode_steps": 10, "reward": "coverage", "speed_kmh": 36.0})
    env = make_env(config, 8, seed=0)
    spec = env.base_env.full_action_spec_unbatched
    actor = make_actor(config, make_qnet(config, dueling=get_loss_entry(loss_name).dueling), spec)
    policy, egreedy = make_exploration(actor, spec["agents", "action"], 1.0, 0.05, 100)
    collector = make_collector(env, policy, frames_per_batch=160, total_frames=320)
    rb = make_buffer(1000, 32, alpha=0.6, beta=0.4, on_disk=False, scratch_dir=None, seed=0)
    loss = make_loss(loss_name, actor, env.base_env, gamma=0.9, loss_function="l2")
    updater = SoftUpdate(loss, tau=0.1)
    optimizer = make_optimizer("adam", loss.parameters(), 1e-3)
    before = {k: v.clone() for k, v in loss.state_dict().items()}
    for data in collector:
        rb.extend(data.reshape(-1).select(*BUFFER_KEYS))
        for _ in range(3):
            sample = rb.sample()
            old_priority = torch.as_tensor(rb.sampler._sum_tree[sample["index"]]).clone()
            out = loss(sample)
            assert torch.isfinite(out["loss"]), out["loss"]
            optimizer.zero_grad()
            out["loss"].backward()
            optimizer.step()
            updater.step()
            rb.update_tensordict_priority(sample)
            new_priority = torch.as_tensor(rb.sampler._sum_tree[sample["index"]])
            assert not torch.allclose(old_priority, new_priority)
            # proportional PER: priority = (td_error reduced over UAVs + eps) ** alpha, td_error >= 0
            assert (sample["td_error"] >= 0).all()
        egreedy.step(data.numel())
    collector.shutdown()
    after = loss.state_dict()
    online = [k for k in before if k.startswith(("value_network_params", "local_value_network_params", "mixer_network_params"))
              and not k.endswith("agent_id")]  # agent_id: the constant one-hot UAV index buffer
    target = [k for k in before if k.startswith("target_")]
    assert online and target
    assert [k for k in online if torch.equal(before[k], after[k])] == []
    assert any(not torch.equal(before[k], after[k]) for k in target)  # the soft update moved the target
    assert egreedy.eps.item() == pytest.approx(0.05)  # 320 frames > 100 annealing frames


@pytest.mark.parametrize("loss_name", LOSSES)
def test_smoke_train_writes_run_folder(tmp_path, loss_name):
    """Smoke test of the run folder's file contract (plus the frame and update counts)."""
    cfg = cfg_for(f"loss={loss_name}")
    metrics = train(cfg, str(tmp_path), progress=False)
    for name in ("config.yaml", "metrics.json", "checkpoint.pt", "learning_curve.png"):
        assert (tmp_path / name).is_file(), name
    saved = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("coverage_score", "fairness", "mean_sinr_db", "episode_reward", "crash_rate", "frames",
                "train_time_s", "versions"):
        assert key in saved, key
    assert saved["frames"] == 256 and saved["updates"] == 4 * 4  # 4 batches of 64 frames, 4 updates each
    assert 0.0 <= saved["coverage_score"] <= 1.0 and torch.isfinite(torch.tensor(saved["episode_reward"]))
    assert saved["versions"]["torchrl"].startswith("0.15")
    assert metrics["loss"] == loss_name


def test_wandb_offline_logger(tmp_path):
    train(cfg_for("logger=wandb", "collector.total_frames=128"), str(tmp_path), progress=False)
    assert any((tmp_path / "wandb").glob("offline-run-*"))


def offline_run_id(folder_name):
    """The run id in W&B's offline folder name `offline-run-<YYYYmmdd_HHMMSS>-<id>`; a second folder
    opened in the same second gets a `-<n>` suffix, which is not part of the id."""
    match = re.fullmatch(r"offline-run-\d{8}_\d{6}-([A-Za-z0-9]+)(?:-\d+)?", folder_name)
    assert match, folder_name
    return match.group(1)


def test_wandb_resume_continues_the_same_run(tmp_path):
    """A stopped run keeps its W&B id in wandb_id.txt; resumed, it logs to that id again (offline:
    a second offline-run folder of the same run, which `wandb sync` merges), and no other id appears."""
    train(cfg_for("logger=wandb", "collector.total_frames=192"), str(tmp_path), stop_after_batches=1, progress=False)
    run_id = (tmp_path / "wandb_id.txt").read_text().strip()
    first = {p.name for p in (tmp_path / "wandb").glob("offline-run-*")}
    assert [offline_run_id(name) for name in first] == [run_id]
    train(cfg_for("logger=wandb", "collector.total_frames=192", f"resume={tmp_path}"), str(tmp_path), progress=False)
    runs = {p.name for p in (tmp_path / "wandb").glob("offline-run-*")}
    assert {offline_run_id(name) for name in runs} == {run_id} and (tmp_path / "wandb_id.txt").read_text().strip() == run_id
    assert (tmp_path / "metrics.json").is_file()


TIMING = ("train_time_s", "frames_per_s", "timers", "versions")


def _csv_logs(run: Path) -> dict[str, str]:
    """The CSV logger's scalar files minus the timing series (names and contents)."""
    files = sorted(run.glob("*/scalars/**/*.csv"))
    names = {str(f.relative_to(f.parents[1])): f for f in files}  # e.g. "train/loss.csv"
    return {k: f.read_text() for k, f in names.items() if not k.startswith("time") and "frames_per_s" not in k}


def assert_same_state(a: dict, b: dict, keys: tuple[str, ...]) -> None:
    for name in keys:
        flat_a, flat_b = _flatten(a[name]), _flatten(b[name])
        assert flat_a.keys() == flat_b.keys(), name
        for k in flat_a:
            if isinstance(flat_a[k], torch.Tensor):
                assert torch.equal(flat_a[k], flat_b[k]), f"{name}/{k}"
            else:
                assert flat_a[k] == flat_b[k], f"{name}/{k}"


def _flatten(tree, prefix=""):
    if isinstance(tree, dict):
        out = {}
        for k, v in tree.items():
            out.update(_flatten(v, f"{prefix}/{k}"))
        return out
    if isinstance(tree, (list, tuple)) and tree and isinstance(tree[0], dict):
        return _flatten(dict(enumerate(tree)), prefix)
    return {prefix: tree}


@pytest.mark.parametrize("stop_after, on_disk", [pytest.param(1, False, marks=pytest.mark.slow),
                                               pytest.param(3, False, marks=pytest.mark.slow), (2, True)])  # 10 s each
def test_resume_equals_uninterrupted(tmp_path, stop_after, on_disk):
    """Stopped after `stop_after` batches (the default in-memory buffer saved to replay_buffer.pt, or
    the memmap buffer of buffer.on_disk=true) and resumed: the same weights, optimizer moments,
    epsilon, metrics and CSV logs as the run left alone."""
    overrides = ("collector.total_frames=320", "loss=double_dqn", "logger=csv", f"buffer.on_disk={str(on_disk).lower()}")
    full = train(cfg_for(*overrides), str(tmp_path / "full"), progress=False)
    part = train(cfg_for(*overrides), str(tmp_path / "part"), stop_after_batches=stop_after, progress=False)
    assert part == {"interrupted": True, "frames": 64 * stop_after}
    assert (tmp_path / "part" / "replay_buffer.pt").is_file() != on_disk and not (tmp_path / "part" / "metrics.json").exists()
    resumed = train(cfg_for(*overrides, f"resume={tmp_path / 'part'}"), str(tmp_path / "part"), progress=False)
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)
    assert (a["frames"], a["updates"]) == (b["frames"], b["updates"]) == (320, 5 * 4)  # 5 batches from frame 64 on, 4 updates each
    assert_same_state(a, b, ("model", "loss", "optimizer", "egreedy"))
    assert a["history"] == b["history"]
    strip = lambda m: json.dumps({k: v for k, v in m.items() if k not in TIMING}, sort_keys=True)  # noqa: E731
    assert strip(full) == strip(resumed)  # as text: one final episode gives NaN intervals (NaN != NaN)
    assert _csv_logs(tmp_path / "full") == _csv_logs(tmp_path / "part") != {}


@pytest.mark.slow  # 13 s: two training runs (make test-slow)
def test_navigator_resume_equals_uninterrupted(tmp_path):
    """The navigator's buffer has transforms (10-step returns, views dropped on write): resumed after
    2 batches, the run ends with the same weights and optimizer state as the run left alone (the
    stored rows go back without passing the transforms again; the n-step window is saved too)."""
    overrides = ("model=navigator", "collector.total_frames=320", "buffer.n_steps=3")
    train(cfg_for(*overrides), str(tmp_path / "full"), progress=False)
    train(cfg_for(*overrides), str(tmp_path / "part"), stop_after_batches=2, progress=False)
    train(cfg_for(*overrides, f"resume={tmp_path / 'part'}"), str(tmp_path / "part"), progress=False)
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)
    assert (a["frames"], a["updates"]) == (b["frames"], b["updates"]) == (320, 5 * 4)
    assert_same_state(a, b, ("model", "optimizer"))


@pytest.mark.slow  # 13 s: two training runs (make test-slow)
def test_resume_without_the_buffer_file_differs(tmp_path):
    """The comparison above can fail: resumed with an empty buffer, the weights differ."""
    overrides = ("collector.total_frames=320", "loss=double_dqn")
    train(cfg_for(*overrides), str(tmp_path / "full"), progress=False)
    train(cfg_for(*overrides), str(tmp_path / "part"), stop_after_batches=2, progress=False)
    ckpt = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)
    ckpt["buffer_file"] = None
    torch.save(ckpt, tmp_path / "part" / "checkpoint.pt")
    train(cfg_for(*overrides, f"resume={tmp_path / 'part'}"), str(tmp_path / "part"), progress=False)
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)["model"]
    assert any(not torch.equal(a[k], b[k]) for k in a)


def test_resume_with_other_env_is_refused(tmp_path):
    train(cfg_for(), str(tmp_path), progress=False)
    with pytest.raises(ValueError, match=r"incompatible config \(env.num_uavs: checkpoint 8 vs now 6") as err:
        train(cfg_for("env.num_uavs=6", f"resume={tmp_path / 'checkpoint.pt'}"), str(tmp_path), progress=False)
    assert "\n" not in str(err.value)


def test_load_policy(tmp_path):
    cfg = cfg_for()
    train(cfg, str(tmp_path), progress=False)
    config = make_env_config(cfg.env)
    env = UAVNavigationEnv(config, num_envs=3, seed=1)
    policy = load_policy(str(tmp_path / "checkpoint.pt"), env)
    td = policy(env.reset())
    action = td["agents", "action"]
    assert action.shape == (3, 8) and action.dtype == torch.long
    assert int(action.min()) >= 0 and int(action.max()) < config.num_actions
    env.step(td)  # the env accepts it
    # greedy: the action is the argmax of the Q-values
    assert torch.equal(action, td["agents", "action_value"].argmax(-1))
    result = evaluate_policy(policy, config, seeds=[5])
    assert 0.0 <= result["mean"]["coverage_score"] <= 1.0
    other = UAVNavigationEnv(config.replace(num_uavs=5), num_envs=1, seed=0)
    with pytest.raises(ValueError, match="incompatible env config .*num_uavs: checkpoint 8 vs env 5"):
        load_policy(str(tmp_path / "checkpoint.pt"), other)
    with pytest.raises(ValueError, match="does not exist"):
        load_policy(str(tmp_path / "nope.pt"), env)


def test_keep_best_selects_the_best_periodic_evaluation(tmp_path):
    """eval.keep_best: the final evaluation and best_policy.pt hold the weights of the best periodic
    evaluation, the untrained network at frame 0 included (recomputed here from the saved file on the
    validation seeds); checkpoint.pt keeps the last."""
    cfg = cfg_for("eval.every_frames=64", "eval.keep_best=true", "eval.seed_offset=400000", "eval.num_seeds=2",
                  "collector.total_frames=384")
    metrics = train(cfg, str(tmp_path), progress=False)
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    scores = {h["frames"]: h["coverage_score"] for h in ckpt["history"]["eval"]}
    assert sorted(scores) == [0, 64, 128, 192, 256, 320, 384]
    first_best = max(scores, key=lambda f: (scores[f], -f))  # the earliest of the best
    assert metrics["selected"] == {"file": "best_policy.pt", "frames": first_best,
                                   "validation_coverage_score": pytest.approx(scores[first_best])}
    config = make_env_config(cfg.env)
    env = UAVNavigationEnv(config, num_envs=1, seed=0)
    again = evaluate_policy(load_policy(str(tmp_path / "best_policy.pt"), env), config, seeds=[400000, 400001])
    assert again["mean"]["coverage_score"] == pytest.approx(scores[first_best], abs=1e-6)
    best = torch.load(tmp_path / "best_policy.pt", weights_only=True)
    assert any(not torch.equal(best["model"][k], ckpt["model"][k]) for k in best["model"]) or first_best == 384
    assert ckpt["frames"] == 384  # the resumable state is the last one


def test_lr_end_decays_the_learning_rate_linearly_over_the_frames(tmp_path):
    """optim.lr_end: the optimizer's learning rate after the last update of a run stopped at frame f
    is lr + (lr_end - lr) * f / total_frames (hand-computed: 1e-3 -> 1e-4 over 384 frames)."""
    cfg = cfg_for("optim.lr=0.001", "optim.lr_end=0.0001", "collector.total_frames=384")
    train(cfg, str(tmp_path), progress=False, stop_after_batches=4)  # 4 batches of 64 frames: frame 256
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert ckpt["frames"] == 256
    assert ckpt["optimizer"]["param_groups"][0]["lr"] == pytest.approx(0.001 - 0.0009 * 256 / 384, rel=1e-9)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["optim.lr_end=-1"], r"optim.lr_end=-1: must be null \(constant learning rate\) or a number >= 0"),
        (["collector.total_frames=-5"], "collector.total_frames=-5: must be a positive integer"),
        (["collector.frames_per_batch=60"], "must be a multiple of collector.num_envs=8"),
        (["env.observation=camera"], "UAVEnvConfig.observation='camera'"),
        (["env.action_mode=continuous"], "need action_mode=discrete"),
        (["logger.backend=tensorboard"], "unknown logger 'tensorboard'"),
        (["collector.total_frames=64"], r"collector.total_frames=64 <= collector.learning_starts=64: the run would make no "
                                        "gradient update"),
        # refused at start-up, not after the whole training run
        (["eval.final_episodes=0"], "eval.final_episodes=0: must be a positive integer"),
        (["eval.num_seeds=0"], "eval.num_seeds=0: must be a positive integer"),
        (["eval.every_frames=-64"], "eval.every_frames=-64: must be a positive integer"),
        (["checkpoint.every_frames=0"], "checkpoint.every_frames=0: must be a positive integer"),
        (["num_threads=0"], "num_threads=0: must be a positive integer"),
        (["seed=-1"], "seed=-1: must be an integer >= 0"),
        (["eval.keep_best=maybe"], "eval.keep_best='maybe': must be true or false"),
    ],
)
def test_bad_input_one_line_error_nothing_written(tmp_path, overrides, message):
    run = tmp_path / "run"
    with pytest.raises(ValueError, match=message) as err:
        train(cfg_for(*overrides), str(run), progress=False)
    assert "\n" not in str(err.value)
    assert not run.exists()


@pytest.mark.slow  # a subprocess (~14 s of imports); the same check in process: test_bad_input_one_line_error_nothing_written
def test_recipe_refuses_a_bad_setting_at_once_in_one_line_exit_2(tmp_path):
    """`python recipes/dqn_train.py eval.final_episodes=0`: exit code 2 and one line naming the key,
    before any training (no run folder is left)."""
    import subprocess
    import sys

    root = Path(CONFIGS).parent
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, str(root / "recipes" / "dqn_train.py"), *TINY, "eval.final_episodes=0",
                           f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert proc.stderr.strip().splitlines() == ["error: eval.final_episodes=0: must be a positive integer"]
    assert not (tmp_path / "run").exists()


def test_unknown_loss_or_preset_is_a_compose_error():
    from hydra.errors import MissingConfigException

    for bad in ("loss=sarsa", "env=huge", "logger=mlflow"):
        with pytest.raises(MissingConfigException, match="Could not find"):
            cfg_for(bad)
    cfg = cfg_for()
    with open_dict(cfg):
        cfg.loss.name = "sarsa"
    with pytest.raises(ValueError, match="loss.name='sarsa': unknown; available"):
        train(cfg, "/nonexistent/never", progress=False)


@pytest.mark.slow
def test_learning_check_small(tmp_path):
    """env=small, the shipped defaults, <= 5 minutes on 2 cores: greedy coverage >= 1.5x random's."""
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose("dqn_train", overrides=["env=small", "logger=csv", "collector.total_frames=100000",
                                              "eval.final_episodes=10"])
    metrics = train(cfg, str(tmp_path), progress=False)
    config = make_env_config(cfg.env)
    seeds = metrics["eval_seeds"]
    random_policy = RandomPolicy(UAVNavigationEnv(config, num_envs=1, seed=0))  # reseeded per episode
    random_cov = evaluate_policy(random_policy, config, seeds)["mean"]["coverage_score"]
    print(f"learning check: DQN {metrics['coverage_score']:.4f} vs random {random_cov:.4f} "
          f"({metrics['coverage_score'] / random_cov:.2f}x) in {metrics['train_time_s']:.0f} s")
    assert metrics["train_time_s"] <= 300
    assert metrics["coverage_score"] >= 1.5 * random_cov


# A loss and a model of one's own, plugged in by import path (this file is importable as test_training).
PLUGIN_CALLS: list[dict] = []


def build_plugin_loss(actor, env, **kwargs):
    """A user's loss: TorchRL's DQNLoss with the L1 TD error (recording what it was given)."""
    from uav_torchrl.objectives import LOSSES

    PLUGIN_CALLS.append(kwargs)
    return LOSSES["dqn"].build(actor, env, **{**kwargs, "loss_function": "l1"})


class LinearQ(torch.nn.Module):
    """A user's model: Q = W x + b on each UAV's own scalars ("agents", "observation") [*, K, d] -> [*, K, A]."""

    in_keys = [("agents", "observation")]

    def __init__(self, num_scalars: int, num_actions: int) -> None:
        super().__init__()
        self.linear = torch.nn.Linear(num_scalars, num_actions)

    def forward(self, x):
        return self.linear(x)


def build_plugin_model(config, observation_spec, model_cfg):
    assert model_cfg["name"] == "test_training:build_plugin_model"
    return LinearQ(observation_spec["agents", "observation"].shape[-1], config.num_actions)


def test_loss_and_model_plugged_in_by_import_path(tmp_path):
    """loss.name / model.name as import paths (as on the command line): the run trains the user's loss
    (given the loss group's gamma) on the user's model; load_policy rebuilds the model from the
    checkpoint, and its greedy move is the argmax of W x + b computed here by hand."""
    PLUGIN_CALLS.clear()
    cfg = cfg_for("loss.name=test_training:build_plugin_loss", "model.name=test_training:build_plugin_model")
    metrics = train(cfg, str(tmp_path), progress=False)
    assert metrics["loss"] == "test_training:build_plugin_loss" and metrics["updates"] == 16
    assert len(PLUGIN_CALLS) == 1 and PLUGIN_CALLS[0]["gamma"] == 0.95  # configs/loss/dqn.yaml
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert sorted(ckpt["model"]) == ["linear.bias", "linear.weight"]
    assert ckpt["loss"]["value_network_params.module.0.module.linear.weight"].ne(0).any()
    config = make_env_config(cfg.env)
    env = UAVNavigationEnv(config, num_envs=2, seed=3)
    td = load_policy(str(tmp_path / "checkpoint.pt"), env)(env.reset())
    by_hand = td["agents", "observation"] @ ckpt["model"]["linear.weight"].T + ckpt["model"]["linear.bias"]
    assert torch.equal(td["agents", "action"], by_hand.argmax(-1))


@pytest.mark.parametrize("override, message", [
    ("loss.name=no_such_module:build", r"loss.name='no_such_module:build': cannot import it \(ModuleNotFoundError"),
    ("model.name=test_training:nothing_here", r"model.name='test_training:nothing_here': cannot import it \(AttributeError"),
    ("model.name=test_training:PLUGIN_CALLS", r"model.name='test_training:PLUGIN_CALLS': not callable \(list\)"),
])
def test_bad_plugin_path_is_one_line(tmp_path, override, message):
    with pytest.raises(ValueError, match=message) as err:
        train(cfg_for(override), str(tmp_path / "run"), progress=False)
    assert "\n" not in str(err.value) and not (tmp_path / "run").exists()


def test_resume_config_takes_the_saved_config_and_lists_every_refused_key(tmp_path):
    """resume=PATH alone gives the saved run config (not the defaults); logger, eval, checkpoint and
    a larger total_frames may change; any other override is refused with every differing key."""
    from uav_torchrl.training import resume_config

    train(cfg_for("env.num_uavs=6"), str(tmp_path), progress=False)
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        bare = compose("dqn_train", overrides=[f"resume={tmp_path}", "logger=csv", "collector.total_frames=512"])
        cfg = resume_config(bare, [f"resume={tmp_path}", "logger=csv", "collector.total_frames=512"])
        assert cfg.env.num_uavs == 6 and cfg.collector.num_envs == 8 and cfg.logger.backend == "csv"
        assert cfg.collector.total_frames == 512 and cfg.buffer.batch_size == 16
        bad = compose("dqn_train", overrides=[f"resume={tmp_path}", "env.num_uavs=5", "optim.lr=0.1"])
        with pytest.raises(ValueError) as err:
            resume_config(bad, [f"resume={tmp_path}", "env.num_uavs=5", "optim.lr=0.1"])
    message = str(err.value)
    assert "env.num_uavs: checkpoint 6 vs now 5" in message and "optim.lr: checkpoint 0.001 vs now 0.1" in message
    assert "\n" not in message
    metrics = train(cfg, str(tmp_path), progress=False)  # continues from 256 to 512 frames
    assert metrics["frames"] == 512


def test_replay_io_round_trip_is_bit_exact_and_compact():
    """pack_storage stores every observation frame once (a next observation repeats the following
    observation; -0.0 is not 0.0: bits are compared); frames of 0/1 values become uint8, as do the
    actions; unpack restores every bit."""
    from tensordict import TensorDict

    from uav_torchrl.algorithms.replay_io import pack_storage, unpack_storage

    g = torch.Generator().manual_seed(0)
    n = 6
    obs = torch.stack([(torch.rand(n, 3, 3, generator=g) > 0.5).float(), torch.rand(n, 3, 3, generator=g)], 1)
    nxt = torch.cat([obs[1:], torch.rand(1, 2, 3, 3, generator=g)])  # rows 0-4: the successors; row 5: new
    obs[3, 1, 0, 0], nxt[2, 1, 0, 0] = 0.0, -0.0  # equal as floats, different bits: two frames
    td = TensorDict({"observation": obs, ("next", "observation"): nxt,
                     ("agents", "action"): torch.randint(0, 5, (n, 4), generator=g)}, [n])
    packed = pack_storage(td)
    frames = packed["observation"]["frames"]
    distinct = {f.numpy().tobytes() for f in torch.cat([obs, nxt]).reshape(-1, 9)}  # by hand: unique bytes
    assert len(frames["as_uint8"]) == len(distinct) == 15  # 12 observation frames + row 5's two + the -0.0 one
    binary = {f.numpy().tobytes() for f in obs[:, 0].reshape(-1, 9)}
    assert int(frames["as_uint8"].sum()) == len(binary) and frames["uint8"].dtype == torch.uint8
    io, inext = packed["observation"]["index"], packed["next/observation"]["index"]
    assert torch.equal(inext[[0, 1, 3, 4]], io[[1, 2, 4, 5]]) and inext[2, 0] == io[3, 0] and inext[2, 1] != io[3, 1]
    assert packed["agents/action"]["data"].dtype == torch.uint8
    back = unpack_storage(packed, n)
    for key in td.keys(True, True):
        a, b = td[key], back[key]
        assert a.dtype == b.dtype and a.shape == b.shape, key
        bits = (lambda t: t.view(torch.int32)) if a.dtype == torch.float32 else (lambda t: t)  # noqa: E731
        assert torch.equal(bits(a), bits(b)), key
    assert str(back["next", "observation"][2, 1, 0, 0].item()) == "-0.0"

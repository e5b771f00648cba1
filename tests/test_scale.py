"""Scale: multi-process collection, compile, the CUDA path, Hydra sweeps (joblib, submitit), sweep folders."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from uav_torchrl.envs import UAVEnvConfig
from uav_torchrl.algorithms.parts import (
    BUFFER_KEYS,
    make_buffer,
    make_collector,
    make_env,
    make_exploration,
    make_optimizer,
    make_update,
    worker_env_fns,
)
from uav_torchrl.objectives import make_loss
from uav_torchrl.training import find_sweep_runs, parse_overrides, register_configs, sweep_name, train
from uav_torchrl.checkpoint import load_checkpoint
from uav_torchrl.policies import load_policy
from uav_torchrl.models.builders import make_actor, make_qnet

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = str(ROOT / "configs")
CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA is not available")
register_configs()

# The small env, shorter: 8 scenarios x 20 steps per batch, 2 batches, 4 updates of 16 per batch.
SMALL = UAVEnvConfig.paper(num_uavs=8, num_antennas=32, floorplan="open", observation="map", speed_kmh=36.0,
                           episode_steps=20)
TINY = [
    "env=small", "env.episode_steps=20", "collector.num_envs=8", "collector.frames_per_batch=160",
    "collector.total_frames=320", "collector.learning_starts=160", "optim.num_updates=4", "buffer.size=1000",
    "buffer.batch_size=16", "eval.num_seeds=1", "eval.every_frames=100000", "eval.final_episodes=1",
    "checkpoint.every_frames=100000",
]


def cfg_for(*overrides: str, hydra: bool = False):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose("dqn_train", overrides=[*TINY, "logger=none", *overrides], return_hydra_config=hydra)


def _policy_parts(config: UAVEnvConfig, eps_init: float, eps_end: float, annealing_frames: int):
    torch.manual_seed(0)
    env = make_env(config, 8, seed=0)
    spec = env.base_env.full_action_spec_unbatched
    qnet = make_qnet(config)
    actor = make_actor(config, qnet, spec)
    policy, egreedy = make_exploration(actor, spec["agents", "action"], eps_init, eps_end, annealing_frames)
    return env, qnet, actor, policy, egreedy


# ------------------------------------------------------------------ parallel collection
@pytest.mark.slow  # 14 s: collector worker processes (make test-slow)
def test_multisync_workers_act_with_the_trainers_weights_and_epsilon():
    """2 worker processes, 4 scenarios each: after update_policy_weights_(), every collected action
    is the main process's greedy action on the collected observation (new weights and epsilon 0);
    before, with epsilon 1, about 1/5 of the actions agree (uniform over 5 moves, as chance would)."""
    env, qnet, actor, policy, egreedy = _policy_parts(SMALL, 1.0, 0.0, 1)
    fns = worker_env_fns(SMALL, 8, 2, seed=0)
    collector = make_collector(env, policy, 160, 480, num_workers=2, env_fns=fns)
    try:
        it = iter(collector)

        def agreement(data) -> float:
            with torch.no_grad():
                greedy = actor(data.exclude(("agents", "action")).clone())["agents", "action"]
            return (greedy == data["agents", "action"]).float().mean().item()

        first = next(it)
        assert first.batch_size == torch.Size([8, 20])  # both workers' scenarios, concatenated
        # the two workers' envs have different seeds: their first start positions differ
        pos = first["agents", "position_m"][:, 0]
        assert not torch.equal(pos[:4], pos[4:])
        assert agreement(first) < 0.5  # epsilon 1: random actions
        egreedy.step(1)  # epsilon 1 -> 0
        with torch.no_grad():  # new weights the workers can only know through the weight sync
            for p in qnet.parameters():
                p.add_(torch.randn_like(p) * 0.05)
        collector.update_policy_weights_()
        second = next(it)
        assert agreement(second) == 1.0
    finally:
        collector.shutdown()


def _loss_rows(run_dir: Path) -> list[float]:
    files = list(run_dir.rglob("scalars/train/loss.csv"))
    assert len(files) == 1, files
    with open(files[0]) as fh:
        return [float(row[1]) for row in csv.reader(fh)]


@pytest.mark.slow  # 16 s: two collector worker processes (make test-slow)
def test_train_two_workers_equal_frames_updates_and_finite_loss(tmp_path):
    """num_workers=2 against 1 at equal frames: the same frames, updates and batches, finite
    losses at the same logging steps, a loadable checkpoint. (The data cannot be identical: each
    worker's env draws from its own generator; equal learning is checked on env=small in the slow
    test below.)"""
    out = {}
    for n in (1, 2):
        run = tmp_path / f"w{n}"
        out[n] = train(cfg_for("logger=csv", f"collector.num_workers={n}"), str(run), progress=False)
        losses = _loss_rows(run)
        # learning starts at 160 frames, i.e. after the first batch: 2 batches of 4 updates
        assert len(losses) == 2 and all(math.isfinite(v) and v > 0 for v in losses)
        assert load_checkpoint(str(run))["cfg"]["collector"]["num_workers"] == n
    for key in ("frames", "updates"):
        assert out[1][key] == out[2][key]
    assert out[2]["frames"] == 320 and out[2]["updates"] == 8
    env = make_env(SMALL, 2, seed=5)
    assert load_policy(str(tmp_path / "w2" / "checkpoint.pt"), env) is not None


def test_num_workers_must_divide_num_envs(tmp_path):
    with pytest.raises(ValueError, match="collector.num_envs=8: must be a multiple of collector.num_workers=3"):
        train(cfg_for("collector.num_workers=3"), str(tmp_path / "r"), progress=False)
    with pytest.raises(ValueError, match="compile='yes': must be true or false"):
        train(cfg_for("compile=yes"), str(tmp_path / "r"), progress=False)
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_two_workers_learn_like_one_on_small(tmp_path):
    """env=small, shipped defaults, 60,000 frames each: both reach greedy coverage >= 1.3x a random
    policy's on the same held-out seeds, and within 30 % of each other (~3 minutes on 2 cores;
    measured 0.147 and 0.132 against random's 0.076)."""
    from uav_torchrl.baselines import RandomPolicy
    from uav_torchrl.envs import UAVNavigationEnv
    from uav_torchrl.evaluation import evaluate_policy

    cov = {}
    for n in (1, 2):
        with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
            cfg = compose("dqn_train", overrides=["env=small", "logger=none", "collector.total_frames=60000",
                                                  "eval.final_episodes=10", f"collector.num_workers={n}"])
        metrics = train(cfg, str(tmp_path / f"w{n}"), progress=False)
        cov[n] = metrics["coverage_score"]
        print(f"num_workers={n}: coverage {cov[n]:.4f}, {metrics['frames_per_s']:.0f} frames/s")
    config = UAVEnvConfig.paper(**OmegaConf.to_container(cfg.env))
    random_policy = RandomPolicy(UAVNavigationEnv(config, num_envs=1, seed=0))  # reseeded per episode
    random_cov = evaluate_policy(random_policy, config, metrics["eval_seeds"])["mean"]["coverage_score"]
    print(f"random: {random_cov:.4f}")
    assert min(cov.values()) >= 1.3 * random_cov
    assert abs(cov[1] - cov[2]) <= 0.3 * max(cov.values())


# ------------------------------------------------------------------ compile and device
def _update_parts(device: str = "cpu", compile: bool = False):
    env, qnet, actor, policy, _ = _policy_parts(SMALL, 1.0, 1.0, 1)
    loss = make_loss("dqn", actor, env.base_env, gamma=0.95, loss_function="l2").to(device)
    optimizer = make_optimizer("adam", loss.parameters(), 1e-3)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(1)
        data = env.rollout(8, policy, break_when_any_done=False).reshape(-1).select(*BUFFER_KEYS)
    return loss, qnet, make_update(loss, optimizer, 10.0, compile=compile), data.to(device)


@pytest.mark.slow  # 146 s: torch.compile's first compilation (make test-slow)
def test_compiled_update_equals_eager_on_cpu():
    """torch.compile of the update: the same losses, gradient norms, td_errors and parameters as
    the eager update over 3 steps on the same batches, to float32 rounding (rtol 1e-4)."""
    results = []
    for compile in (False, True):
        loss, qnet, update, data = _update_parts(compile=compile)
        rows = []
        for i in range(3):
            sample = data[i * 16:(i + 1) * 16].clone()
            value, grad_norm = update(sample)
            rows.append((value.item(), grad_norm.item(), sample["td_error"].clone()))
        results.append((rows, [p.detach().clone() for p in qnet.parameters()]))
    (eager, p_eager), (compiled, p_compiled) = results
    for (l0, g0, td0), (l1, g1, td1) in zip(eager, compiled):
        assert l1 == pytest.approx(l0, rel=1e-4) and g1 == pytest.approx(g0, rel=1e-4)
        torch.testing.assert_close(td1, td0, rtol=1e-4, atol=1e-5)
    assert eager[0][0] != eager[2][0]  # the steps changed the network
    for a, b in zip(p_eager, p_compiled):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)


@CUDA
def test_cuda_end_to_end(tmp_path):
    """device=cuda: env, policy, replay storage and loss on the GPU; the update needs no host sync."""
    loss, qnet, update, data = _update_parts(device="cuda")
    rb = make_buffer(1000, 16, 0.6, 0.4, False, None, seed=0, device="cuda")
    rb.extend(data)
    assert rb.storage.device.type == "cuda" and rb.sampler.device.type == "cuda"  # PER trees on the GPU too
    sample = rb.sample()
    assert sample["observation"].device.type == "cuda"
    update(sample)  # warm-up (optimizer state)
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        value, grad_norm = update(rb.sample())
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert value.device.type == "cuda" and math.isfinite(value.item())
    for compile in ("false", "true"):
        metrics = train(cfg_for("device=cuda", f"compile={compile}"), str(tmp_path / compile), progress=False)
        assert metrics["frames"] == 320 and math.isfinite(metrics["coverage_score"])


# ------------------------------------------------------------------ sweep folders
def test_parse_overrides_types():
    assert parse_overrides(["seed=1", "loss=double_dqn", "env.num_uavs=16", "optim.lr=0.01", "+x=[1,2]",
                            "~eval.seed_offset", "env.observation=map"]) == {
        "seed": 1, "loss": "double_dqn", "env.num_uavs": 16, "optim.lr": 0.01, "x": [1, 2],
        "eval.seed_offset": None, "env.observation": "map",
    }


def test_find_sweep_runs_order_skips_and_errors(tmp_path):
    sweep = tmp_path / "sweep"
    for job, (seed, loss) in {0: (0, "dqn"), 1: (0, "vdn"), 2: (1, "dqn"), 10: (1, "vdn")}.items():
        run = sweep / str(job)
        (run / ".hydra").mkdir(parents=True)
        (run / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump([f"seed={seed}", f"loss={loss}"]))
        if job != 1:
            (run / "checkpoint.pt").write_bytes(b"")
    (sweep / "2" / "metrics.json").write_text("{}")
    runs = find_sweep_runs(sweep)
    assert [Path(d).name for _, d in runs] == ["0", "2", "10"]  # job order, not "10" < "2"; job 1 unfinished
    assert runs[2][0] == {"seed": 1, "loss": "vdn"}
    assert [Path(d).name for _, d in find_sweep_runs(sweep, require=("checkpoint.pt", "metrics.json"))] == ["2"]
    assert len(find_sweep_runs(sweep, require=())) == 4
    with pytest.raises(ValueError, match="does not exist"):
        find_sweep_runs(tmp_path / "nope")
    with pytest.raises(ValueError, match="holds no run"):
        find_sweep_runs(sweep, require=("nothing.txt",))


def test_sweep_name_is_none_outside_a_multirun():
    assert sweep_name() is None


def test_joblib_is_the_multirun_default_and_slurm_config_renders(tmp_path, monkeypatch):
    """-m uses the joblib launcher unless told otherwise; hydra/launcher=slurm gives sbatch the
    documented keys (rendered by submitit itself, with a stand-in srun on PATH)."""
    import submitit
    from hydra_plugins.hydra_submitit_launcher.config import BaseQueueConf

    assert cfg_for(hydra=True).hydra.launcher._target_.endswith("JoblibLauncher")
    cfg = cfg_for("hydra/launcher=slurm", "hydra.launcher.partition=gpu", "hydra.launcher.gpus_per_node=1",
                  "hydra.launcher.timeout_min=90", "hydra.launcher.cpus_per_task=3", "hydra.launcher.account=lab",
                  f"hydra.sweep.dir={tmp_path}", hydra=True)
    params = OmegaConf.to_container(cfg.hydra.launcher, resolve=False)
    assert params.pop("_target_").endswith("SlurmLauncher")
    # the same mapping as hydra_submitit_launcher's SlurmLauncher.launch
    folder, max_timeout = params.pop("submitit_folder"), params.pop("max_num_timeout")
    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "srun").write_text("#!/bin/sh\nexit 0\n")
    (tmp_path / "bin" / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{tmp_path / 'bin'}{os.pathsep}{os.environ['PATH']}")
    executor = submitit.AutoExecutor(cluster="slurm", folder=folder.replace("${hydra.sweep.dir}", str(tmp_path)),
                                     slurm_max_num_timeout=max_timeout)
    base = set(OmegaConf.structured(BaseQueueConf).keys())
    params["name"] = "dqn_train"
    executor.update_parameters(**{k if k in base else f"slurm_{k}": v for k, v in params.items()})
    text = executor._executor._make_submission_file_text("python recipes/dqn_train.py", "uid")
    for line in ("--partition=gpu", "--gpus-per-node=1", "--time=90", "--cpus-per-task=3", "--account=lab",
                 "--mem=16GB", "--job-name=dqn_train"):
        assert f"#SBATCH {line}\n" in text


def _multirun(sweep_dir: Path, *launcher: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "recipes" / "dqn_train.py"), "-m", "seed=0,1", *launcher, *TINY,
           "logger=csv", f"hydra.sweep.dir={sweep_dir}"]
    env = {**os.environ, "RL_WARNINGS": "False", "HYDRA_FULL_ERROR": "1"}
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.slow  # 83 s per launcher: a two-run sweep in subprocesses (make test-slow)
@pytest.mark.parametrize("launcher", ["joblib", "submitit_local"])
def test_smoke_two_run_multirun(tmp_path, launcher):
    """`python recipes/dqn_train.py -m seed=0,1 hydra/launcher=...`: two run folders, each with its
    own seed in config.yaml and metrics.json, both in one W&B group (the sweep's name)."""
    sweep = tmp_path / f"seeds_{launcher}"
    proc = _multirun(sweep, f"hydra/launcher={launcher}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    multirun = yaml.safe_load((sweep / "multirun.yaml").read_text())
    expected = {"joblib": "JoblibLauncher", "submitit_local": "LocalLauncher"}[launcher]
    assert multirun["hydra"]["launcher"]["_target_"].endswith(expected)
    if launcher == "submitit_local":
        assert (sweep / ".submitit").is_dir()
    for seed in (0, 1):
        run = sweep / str(seed)  # hydra.sweep.subdir = job number; seed=0,1 is jobs 0, 1
        config = yaml.safe_load((run / "config.yaml").read_text())
        metrics = json.loads((run / "metrics.json").read_text())
        assert config["seed"] == seed and metrics["seed"] == seed
        assert config["logger"]["group"] == sweep.name
        assert metrics["frames"] == 320 and (run / "checkpoint.pt").is_file()
    runs = find_sweep_runs(sweep, require=("checkpoint.pt", "metrics.json"))
    assert [(o["seed"], Path(d).name) for o, d in runs] == [(0, "0"), (1, "1")]
    assert runs[0][0]["env"] == "small" and runs[0][0]["collector.total_frames"] == 320

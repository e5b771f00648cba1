"""SIGINT / SIGTERM end a run cleanly: checkpoint kept, one line said, no half-written metrics.json,
the previous handlers back; ``resume=PATH`` alone continues the run.

The signals are real (``os.kill``), sent from outside the process (the recipe test) or from inside
at a chosen point of the run (a wrapped evaluation call), so the handlers do the work.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from uav_torchrl.training import register_configs, train

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = str(ROOT / "configs")
register_configs()

DQN_TINY = [
    "env=small", "collector.num_envs=8", "collector.frames_per_batch=64", "collector.learning_starts=64",
    "optim.num_updates=4", "buffer.size=1000", "buffer.batch_size=16", "eval.num_seeds=1",
    "eval.every_frames=100000", "eval.final_episodes=1", "logger=none", "env.episode_steps=20",
]
DDPG_TINY = [
    "logger=none", "collector.num_envs=8", "collector.frames_per_batch=64", "collector.learning_starts=128",
    "optim.num_updates=2", "buffer.batch_size=64", "eval.every_frames=128", "eval.num_seeds=1",
    "eval.final_episodes=1", "env.episode_steps=20",
]


def compose_cfg(name: str, overrides: list[str]):
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        return compose(name, overrides=overrides)


def kill_self_when(module, name: str, sig: int, when=lambda *a, **k: True):
    """Wrap module.name so that a call for which ``when`` holds first sends ``sig`` to this process."""
    real = getattr(module, name)

    def wrapped(*args, **kwargs):
        if when(*args, **kwargs):
            os.kill(os.getpid(), sig)
        return real(*args, **kwargs)

    return wrapped


def handlers():
    return signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)


def signal_the_recipe(recipe: str, overrides: list[str], run: Path, sig: int, cwd: Path):
    """Starts `python recipes/<recipe>.py`, sends ``sig`` once its first checkpoint exists; (rc, out + err, env)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    cmd = [sys.executable, str(ROOT / "recipes" / f"{recipe}.py"), *overrides, "checkpoint.every_frames=64",
           f"hydra.run.dir={run}"]
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (run / "checkpoint.pt").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=120)
    return proc.returncode, out + err, env


@pytest.mark.slow  # 90 s: two recipe subprocesses (make test-slow); the SIGINT twin, exit 130, stays in make test
def test_sigterm_to_the_recipe_exits_143_then_resume_from_the_path_alone(tmp_path):
    """A real SIGTERM from outside to `python recipes/dqn_train.py`: exit 143 (128 + 15, what SLURM and
    submitit read as "stopped"), one line, a checkpoint short of the budget and no metrics.json;
    `resume=DIR` alone (no other override) finishes it with exit 0."""
    run = tmp_path / "run"
    rc, said, env = signal_the_recipe("dqn_train", [*DQN_TINY, "collector.total_frames=1280"], run, signal.SIGTERM,
                                      tmp_path)
    assert rc == 143, said[-2000:]
    lines = [ln for ln in said.splitlines() if "SIGTERM" in ln]
    assert len(lines) == 1 and "checkpoint written" in lines[0] and f"resume={run}" in lines[0], said
    assert "Traceback" not in said
    ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
    assert 64 <= ckpt["frames"] < 1280 and not (run / "metrics.json").exists()

    resumed = subprocess.run([sys.executable, str(ROOT / "recipes" / "dqn_train.py"), f"resume={run}"],
                             cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["frames"] == 1280 and metrics["updates"] == 4 * 20  # 20 batches, each learns (64 >= learning_starts)
    assert torch.load(run / "checkpoint.pt", weights_only=True)["frames"] == 1280


def test_sigint_to_the_ddpg_recipe_exits_130(tmp_path):
    """A real SIGINT (Ctrl-C) to `python recipes/ddpg_ec3_train.py`: exit 130 (128 + 2), a checkpoint short
    of the budget, no metrics.json, no traceback."""
    run = tmp_path / "run"
    rc, said, _ = signal_the_recipe("ddpg_ec3_train", [*DDPG_TINY, "collector.total_frames=1280"], run,
                                    signal.SIGINT, tmp_path)
    assert rc == 130, said[-2000:]
    assert "Traceback" not in said and len([ln for ln in said.splitlines() if "SIGINT" in ln]) == 1, said
    assert 64 <= torch.load(run / "checkpoint.pt", weights_only=True)["frames"] < 1280
    assert not (run / "metrics.json").exists()


def test_dqn_sigterm_in_the_final_evaluation(tmp_path, monkeypatch, capsys):
    import uav_torchrl.training.phases as T

    before = handlers()
    final = lambda actor, config, seeds, device: seeds[0] >= 200000  # noqa: E731 - the final evaluation's seeds
    monkeypatch.setattr(T, "greedy_evaluation", kill_self_when(T, "greedy_evaluation", signal.SIGTERM, final))
    cfg = compose_cfg("dqn_train", [*DQN_TINY, "collector.total_frames=128"])
    out = train(cfg, str(tmp_path), progress=False)
    assert out == {"interrupted": True, "frames": 128, "stage": "final_evaluation", "signal": "SIGTERM"}
    assert handlers() == before
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["frames"] == 128
    assert not (tmp_path / "metrics.json").exists() and not (tmp_path / "metrics.json.tmp").exists()
    said = [ln for ln in capsys.readouterr().out.splitlines() if "SIGTERM" in ln]
    assert len(said) == 1 and "during the final evaluation" in said[0]
    monkeypatch.undo()
    done = train(compose_cfg("dqn_train", [*DQN_TINY, "collector.total_frames=128", f"resume={tmp_path}"]),
                   str(tmp_path), progress=False)  # resumed at the budget: only the evaluation runs
    assert done["frames"] == 128 and (tmp_path / "metrics.json").is_file()

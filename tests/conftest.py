"""Shared fixtures of the test suite."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

# One intra-op thread, deliberately: the tests run small tensors, and on the shared 2-core machine a
# second OpenMP thread made every transcendental call (sin, exp, log) on a 216-element tensor cost
# ~15 ms in barrier waits (2 us with one thread) whenever other jobs kept the cores busy.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def one_thread():
    """Every test starts with one thread, and a training run that sets its own count cannot leak it."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA is not available")
DEVICES = ["cpu", pytest.param("cuda", marks=CUDA)]


@pytest.fixture(params=DEVICES)
def device(request) -> torch.device:
    """Every device the physics must run on: the CPU, and CUDA where there is one."""
    return torch.device(request.param)


@pytest.fixture
def write_floorplan(tmp_path: Path):
    """Write a floor plan to tmp_path: a dict is dumped as YAML, a str is written verbatim."""
    counter = iter(range(1_000_000))

    def write(content, name: str | None = None) -> str:
        path = tmp_path / f"{name or f'plan{next(counter)}'}.yaml"
        path.write_text(content if isinstance(content, str) else yaml.safe_dump(content))
        return str(path)

    return write


TINY_TEAM = ["model=team", "env=small", "logger=none", "collector.num_envs=2", "collector.frames_per_batch=40",
             "collector.total_frames=80", "eval.every_frames=80", "eval.num_seeds=1", "eval.final_episodes=1",
             "checkpoint.every_frames=80", "model.dim=16", "model.conv_channels=4", "env.episode_steps=20"]


@pytest.fixture
def tiny_team_config():
    """configs/dqn_train.yaml with model=team at a smoke test's size (2 scenarios, 80 frames, a
    16-wide network on env=small), plus the given overrides."""
    from hydra import compose, initialize_config_dir

    from uav_torchrl.training import register_configs

    register_configs()

    def make(*overrides: str):
        with initialize_config_dir(config_dir=str(Path(__file__).resolve().parents[1] / "configs"), version_base="1.3"):
            return compose("dqn_train", overrides=[*TINY_TEAM, *overrides])

    return make

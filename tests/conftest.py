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


# malformed floor-plan files (a dict is dumped as YAML, a str written as it is; the file's area_m is
# 100 m) and a word the one-line ValueError must hold: test_world loads them, test_env builds envs on them
MALFORMED_PLANS = {
    "not a mapping": ("- [0, 0, 1, 1]\n", "mapping"),
    "missing walls": ({"area_m": 100}, "walls=None"),
    "three numbers": ({"area_m": 100, "walls": [[10, 50, 90]]}, "walls[0]=[10, 50, 90]"),
    "outside": ({"area_m": 100, "walls": [[50, 20, 50, 120]]}, "walls[0]=[50, 20, 50, 120]"),
    "zero length": ({"area_m": 100, "walls": [[30, 40, 30, 40]]}, "walls[0]=[30, 40, 30, 40]"),
    "invalid yaml": ("area_m: 100\nwalls: [[1, 2\n", "YAML"),
    "bad area": ({"area_m": -5, "walls": []}, "area_m=-5"),
    "near a corner": ({"area_m": 100, "walls": [[3, 3, 3, 40]]}, "corner"),
    "not numbers": ({"area_m": 100, "walls": [["a", 1, 2, 3]]}, "walls[0]"),
}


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


def random_continuous_moves(env, seed: int, steps: int = 15):
    """``steps`` random continuous moves of ``env`` (heading uniform in [-pi, pi), fraction of a step in
    [0, 1)) from a reset with ``seed``; each checked never to cross a wall nor leave the hall.

    Yields (before, target, after, blocked, next): positions [B, K, 2] before the move, where the
    full commanded move ends, after it; blocked [B, K] bool, the commanded segment touches a wall or
    leaves the hall (by hand, from the geometry); the step's "next" TensorDict.
    """
    import math

    from uav_torchrl.world import crosses_walls

    env.set_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    td = env.reset()
    step_m, area_m = env.config.step_length_m, env.config.area_m
    for _ in range(steps):
        u = torch.rand(*td["agents", "position_m"].shape[:-1], 2, generator=gen)
        action = torch.stack([(2 * u[..., 0] - 1) * math.pi, u[..., 1]], -1)
        before = td["agents", "position_m"].clone()
        td["agents", "action"] = action
        td = env.step(td)["next"]
        after = td["agents", "position_m"]
        assert not crosses_walls(before, after, env.walls_m).any()
        assert ((after >= 0) & (after <= area_m)).all()
        heading = torch.stack([torch.cos(action[..., 0]), torch.sin(action[..., 0])], -1)
        target = before + (action[..., 1] * step_m)[..., None] * heading
        blocked = crosses_walls(before, target, env.walls_m) | ((target < 0) | (target > area_m)).any(-1)
        yield before, target, after, blocked, td

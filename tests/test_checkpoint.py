"""The shipped checkpoint (checkpoints/navigator_paper_hall.pt) is what the README says it is.

The README gives the command of the checkpoint's run (the line marked "the shipped checkpoint's
run", with the frame count its policy was kept at) and the checkpoint's paper-hall score in its
results table. The checkpoint saves the config it was trained with (``ckpt["cfg"]``) and its
frame count: the command, composed by Hydra, must give that config, and the frame count must match.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from uav_torchrl.training import register_configs
from uav_torchrl.checkpoint import REMOVED_OPTIONS

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
CHECKPOINT = ROOT / "checkpoints" / "navigator_paper_hall.pt"
register_configs()


def flat(tree: dict, prefix: str = "") -> dict[str, object]:
    """{"a.b": leaf} for every leaf of a nested dict."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def readme_run_line() -> str:
    lines = [line for line in README.splitlines() if "# the shipped checkpoint's run" in line]
    assert len(lines) == 1, "README.md: one command line marked '# the shipped checkpoint's run'"
    return lines[0]


def test_readme_command_gives_the_checkpoints_saved_config():
    command = readme_run_line().split("#")[0]
    words = shlex.split(command)
    assert words[:2] == ["python", "recipes/dqn_train.py"], command
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        composed = flat(OmegaConf.to_container(compose("dqn_train", overrides=words[2:]), resolve=True))
    saved = flat(torch.load(CHECKPOINT, map_location="cpu", weights_only=True)["cfg"])
    # every setting the checkpoint saved; options added to the recipe since are not in it, and an
    # option removed since may be in it only at the default it had (the run did not use it)
    removed = {key for key, value in saved.items() if key not in composed and key in REMOVED_OPTIONS
               and value == REMOVED_OPTIONS[key]}
    differ = {key: (saved[key], composed.get(key, "<missing>")) for key in saved.keys() - removed
              if composed.get(key, "<missing>") != saved[key]}
    assert not differ, f"the README's command differs from the checkpoint's config (saved, composed): {differ}"
    assert saved["seed"] == 5 and saved["eval.every_frames"] == 25600 and saved["eval.num_seeds"] == 4
    assert removed == {"eval.weights", "shaping.target", "shaping.move_cost", "time_limit"}  # saved at their defaults


def old_checkpoint(**changes) -> dict:
    """A checkpoint dict as written before the options were removed: each at its default, but ``changes``."""
    from uav_torchrl.envs import UAVEnvConfig
    from uav_torchrl.checkpoint import FORMAT

    cfg = {"time_limit": "truncated", "shaping": {"weight": 1.0, "target": "never_covered", "move_cost": 0.0},
           "eval": {"keep_best": True, "weights": "online"}, "env": {"observation": "local", "compass": False, "role": False}}
    env_config = {**UAVEnvConfig.paper(observation="local").to_dict(), "compass": False, "role": False}
    for key, value in changes.items():
        *parents, leaf = key.split("__")
        tree = env_config if parents == ["env_config"] else cfg
        for part in parents if parents != ["env_config"] else []:
            tree = tree[part]
        tree[leaf] = value
    return {"format": FORMAT, "env_config": env_config, "cfg": cfg, "model_cfg": {}, "model": {}}


def test_an_old_checkpoint_loads_without_the_removed_options(tmp_path):
    """Removed options at their defaults are dropped from the saved run config and env config."""
    from uav_torchrl.envs import UAVEnvConfig
    from uav_torchrl.checkpoint import load_checkpoint, save_checkpoint

    save_checkpoint(old_checkpoint(), str(tmp_path / "old.pt"))
    ckpt = load_checkpoint(str(tmp_path / "old.pt"))
    assert ckpt["cfg"] == {"shaping": {"weight": 1.0}, "eval": {"keep_best": True}, "env": {"observation": "local"}}
    assert UAVEnvConfig(**ckpt["env_config"]) == UAVEnvConfig.paper(observation="local")


@pytest.mark.parametrize("change, message", [
    ({"env_config__compass": True}, "env.compass=True"), ({"env__role": True}, "env.role=True"),
    ({"time_limit": "terminal"}, "time_limit='terminal'"), ({"shaping__move_cost": 0.02}, "shaping.move_cost=0.02"),
    ({"shaping__target": "uncovered_now"}, "shaping.target='uncovered_now'"), ({"eval__weights": "target"}, "eval.weights='target'"),
])
def test_a_checkpoint_that_used_a_removed_option_is_refused(tmp_path, change, message):
    from uav_torchrl.checkpoint import load_checkpoint, save_checkpoint

    save_checkpoint(old_checkpoint(**change), str(tmp_path / "old.pt"))
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        load_checkpoint(str(tmp_path / "old.pt"))
    assert "\n" not in str(info.value) and "removed" in str(info.value)


@pytest.mark.parametrize("name", ["navigator_paper_hall.pt", "team_navigator_paper_hall.pt"])
def test_every_shipped_checkpoint_loads(name):
    """Each checkpoints/*.pt (saved before the removal) gives its env config and a policy that acts."""
    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.checkpoint import load_checkpoint
    from uav_torchrl.policies import load_policy

    path = str(ROOT / "checkpoints" / name)
    assert {p.name for p in (ROOT / "checkpoints").glob("*.pt")} == {"navigator_paper_hall.pt", "team_navigator_paper_hall.pt"}
    config = UAVEnvConfig(**load_checkpoint(path)["env_config"]).replace(num_uavs=4, num_antennas=8)
    env = UAVNavigationEnv(config, num_envs=1, seed=0)
    td = load_policy(path, env)(env.reset())
    assert td["agents", "action"].shape == (1, 4)


def test_readme_states_the_frames_the_policy_was_kept_at():
    kept = re.search(r"kept at ([\d,]+) frames", readme_run_line())
    assert kept, "README.md: the shipped checkpoint's line says 'kept at N frames'"
    assert int(kept.group(1).replace(",", "")) == torch.load(CHECKPOINT, map_location="cpu", weights_only=True)["frames"]


@pytest.mark.slow
def test_checkpoint_scores_the_readmes_paper_hall_number():
    """About 30 s: the five held-out test episodes of the README's table."""
    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.evaluation import evaluate_policy
    from uav_torchrl.policies import load_policy

    row = next(line for line in README.splitlines() if line.startswith("| navigator (ours, per-UAV DQN), the shipped checkpoint"))
    mean, half_width = map(float, re.search(r"([\d.]+) ± ([\d.]+)", row).groups())
    ckpt = torch.load(CHECKPOINT, map_location="cpu", weights_only=True)
    config = UAVEnvConfig(**ckpt["env_config"]).replace(**ckpt["cfg"]["eval"]["env"])
    torch.set_num_threads(1)
    policy = load_policy(str(CHECKPOINT), UAVNavigationEnv(config, num_envs=1, seed=0))
    score = evaluate_policy(policy, config, seeds=range(100000, 100005))["summary"]["coverage_score"]
    assert round(score["mean"], 3) == mean and round(score["half_width"], 3) == half_width

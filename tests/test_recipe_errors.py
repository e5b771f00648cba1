"""One error style in every recipe: a bad config or input is one line ``error: ...`` naming the key
and the value, and exit code 2, before any long work (issue 26 item 3).

Each recipe runs in this process (its ``main`` under ``run_or_exit``, Hydra included, with the
command line patched in); a few cases run as real subprocesses for the exit code.
"""

from __future__ import annotations

import functools
import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra.core.global_hydra import GlobalHydra

from uav_torchrl.cli import run_or_exit

ROOT = Path(__file__).resolve().parents[1]
NAVIGATOR = str(ROOT / "checkpoints" / "navigator_paper_hall.pt")
TEAM = str(ROOT / "checkpoints" / "team_navigator_paper_hall.pt")
SLOW_S = 60.0  # an error reported later than this came after long work (training: minutes)


@pytest.fixture(scope="module")
def plans(tmp_path_factory) -> dict[str, str]:
    """Bad floor-plan files: a wall outside the hall, a NaN coordinate, YAML that does not parse, a missing file."""
    d = tmp_path_factory.mktemp("plans")
    files = {"outside": "area_m: 100\nwalls:\n  - [0, 50, 150, 50]\n",
             "nan": "area_m: 100\nwalls:\n  - [0, .nan, 50, 50]\n",
             "malformed": "area_m: 100\nwalls: [[0, 50\n"}
    for name, text in files.items():
        (d / f"{name}.yaml").write_text(text)
    return {name: str(d / f"{name}.yaml") for name in [*files, "missing"]}


# (bad input: overrides with {plan} placeholders, words the one line must hold)
ENV_INPUTS = {
    "wall_outside": (["env.floorplan={outside}"], ["walls[0]", "[0, 50, 150, 50]", "outside"]),
    "nan_coordinate": (["env.floorplan={nan}"], ["walls[0]", "nan", "finite"]),
    "malformed_yaml": (["env.floorplan={malformed}"], ["malformed.yaml", "not valid YAML"]),
    "negative_uavs": (["env.num_uavs=-3"], ["num_uavs=-3"]),
    "missing_plan": (["env.floorplan={missing}"], ["floorplan=", "missing.yaml", "not found"]),
}
SEEDS = {"seeds_zero": (["seeds=0"], ["seeds=0", ">= 1"]), "seeds_text": (["seeds=abc"], ["seeds='abc'", "integer"])}
POLICIES = {"unknown_policy": (["policies=[random,nosuch]"], ["policies=", "'nosuch'", "allowed"])}
FIGURES = ["fig2a_coverage_vs_range", "fig2b_reward_vs_epoch", "fig2c_trajectory", "fig3a_convergence_vs_sampling",
           "fig3b_learning_rate", "fig3c_uav_speed", "ablation_losses"]
WITH_POLICIES = {"fig2a_coverage_vs_range", "fig3a_convergence_vs_sampling"}
NOWHERE = "/nonexistent/checkpoint.pt"
MISSING_CKPT = {  # (the override, the key the line names)
    **{fig: (f"checkpoints.dqn={NOWHERE}", "checkpoints.dqn") for fig in FIGURES[:4]},
    "fig3b_learning_rate": (f"checkpoints={{0.001: [{NOWHERE}]}}", "checkpoints.0.001"),
    "fig3c_uav_speed": (f"checkpoints={{10: [{NOWHERE}]}}", "checkpoints.10"),
    "ablation_losses": (f"checkpoints={{dqn/rss: [{NOWHERE}]}}", "checkpoints.dqn/rss"),
}


def _cases():
    cases = []
    evaluate = ["policies=[random]", "seeds=1", "upper_bound=false", "flight_bound=false"]
    for name, (args, words) in {**ENV_INPUTS, **SEEDS, **POLICIES}.items():
        cases.append(("evaluate", evaluate + args, words, name))
    cases.append(("evaluate", ["policies=[dqn]", "checkpoints.dqn={NOWHERE}"],
                  ["checkpoints.dqn", "{NOWHERE}", "does not exist"], "missing_checkpoint"))
    names = {  # issue 32: the team navigator is team, dqn a Q-network; checkpoints is a mapping of one path each
        "team_as_dqn": (["policies=[dqn]", f"checkpoints.dqn={TEAM}"], ["checkpoints.dqn=", "team navigator", "name it team"]),
        "dqn_as_team": (["policies=[team]", f"checkpoints.team={NAVIGATOR}"], ["checkpoints.team=", "DQN", "name it dqn"]),
        "checkpoints_string": (["policies=[dqn]", f"checkpoints={TEAM}"],
                               ["checkpoints=", "mapping", f"'checkpoints={{team: {TEAM}}}'"]),
        "checkpoint_key": ([f"checkpoint={TEAM}"], ["checkpoint=", f"'checkpoints={{team: {TEAM}}}'", "policies=[team]"]),
        "checkpoint_unused": (["policies=[lloyd]", f"checkpoints.team={TEAM}"], ["checkpoints.team=", "not in policies"]),
        "checkpoints_list": (["policies=[team]", f"checkpoints={{team: [{TEAM},{TEAM}]}}"], ["checkpoints.team=", "one path"]),
        "team_without_checkpoint": (["policies=[team]"], ["checkpoints.team=None", "model=team"]),
        "one_unknown_name": (["policies=lloid"], ["policies=['lloid']", "unknown policy 'lloid'"]),
        "policy_twice": (["policies=[lloyd,lloyd]"], ["policies=", "twice"]),
        "seed_key": (["seed=7"], ["seed=7", "seed_offset=7 seeds=1"]),
        "level_text": (["level=abc"], ["level='abc'", "number"]),
        "threads_zero": (["num_threads=0"], ["num_threads=0", ">= 1"]),
        "device_unknown": (["device=gpu"], ["device='gpu'", "torch device"]),
        "bound_not_bool": (["upper_bound=maybe"], ["upper_bound='maybe'", "true or false"]),
    }
    for name, (args, words) in names.items():
        cases.append(("evaluate", ["seeds=1", "upper_bound=false", "flight_bound=false", *args], words, name))
    cases.append(("evaluate", ["env=nosuch"], ["env/nosuch", "Available options"], "unknown_preset"))  # Hydra's own error
    cases.append(("evaluate", ["policies=[dqn]", f"checkpoints.dqn={NAVIGATOR}", "env.observation=rss"],
                  ["observation", "'local'", "'rss'"], "navigator_rss"))
    render = [f"checkpoint={NAVIGATOR}", "out={tmp}/x.gif"]
    for name, (args, words) in ENV_INPUTS.items():
        cases.append(("render_episode", render + args, words, name))
    cases.append(("render_episode", ["checkpoint={NOWHERE}"], ["{NOWHERE}", "does not exist"],
                  "missing_checkpoint"))
    cases.append(("render_episode", render + ["env.observation=rss"], ["observation", "'local'", "'rss'"], "navigator_rss"))
    render_inputs = {  # before the episode (issue 32)
        "checkpoints_key": ([f"checkpoints={TEAM}"], ["checkpoints=", "checkpoint=PATH"]),
        "seed_text": (["seed=abc"], ["seed='abc'", "integer"]),
        "seeds_key": (["seeds=3"], ["seeds=3", "one episode", "seed=S"]),
        "every_zero": (["every=0"], ["every=0", ">= 1"]),
        "out_not_gif": (["out={tmp}/x.png"], ["out=", "x.png", ".gif"]),
        "out_folder_missing": (["out={NOWHERE}.gif"], ["out=", "/nonexistent", "does not exist"]),
        "still_folder_missing": (["still=/nonexistent/x.png"], ["still=", "/nonexistent", "does not exist"]),
    }
    for name, (args, words) in render_inputs.items():
        cases.append(("render_episode", render + args, words, name))
    for fig in FIGURES:  # the whole path of each figure recipe; every input: test_figure_inputs_are_checked_first
        override, key = MISSING_CKPT[fig]
        cases.append((fig, [override], [key, NOWHERE], "missing_checkpoint"))
        cases.append((fig, SEEDS["seeds_zero"][0], SEEDS["seeds_zero"][1], "seeds_zero"))
    for name in ("wall_outside", "negative_uavs"):
        args, words = ENV_INPUTS[name]
        cases.append(("ddpg_ec3_train", args, words, name))
        cases.append(("bench_train", ["frames=1", *args], words, name))
    cases.append(("bench_train", ["frames=0"], ["frames=0", ">= 1"], "frames_zero"))
    train = {  # dqn_train, the one runner's recipe (issue 32): refused before any file is written
        "team_with_dqn_loss": (["model=team", "loss=dqn"], ["loss=dqn", "model=team trains with loss=mappo or loss=goal_dqn"]),
        "unread_key": (["model=team", "buffer.size=5"], ["buffer.size", "not read by loss=mappo"]),
        "unread_group_key": (["model=team", "exploration.eps_init=0.5"], ["exploration.eps_init", "not read by"]),
        "lr_text": (["optim.lr=fast"], ["optim.lr='fast'", "number > 0"]),
        "team_lr_text": (["model=team", "optim.lr=fast"], ["optim.lr='fast'", "number > 0"]),
        "unknown_loss": (["loss=nonexistent"], ["loss/nonexistent", "Available options", "mappo"]),
        "unknown_loss_name": (["loss.name=sarsa"], ["loss.name='sarsa'", "unknown", "goal_dqn"]),
        "below_one_batch": (["model=team", "collector.total_frames=800"], ["collector.total_frames=800", "less than one batch"]),
        "bad_loss_type": (["model=team", "loss.epochs=four"], ["loss:", "'four'", "Integer"]),
        "navigator_needs_views": (["model=navigator", "env.observation=rss"], ["model=navigator", "env.observation=local"]),
        "mistyped_top_key": (["sede=3"], ["sede=3", "not a key of this recipe"]),
    }
    for name, (args, words) in train.items():
        cases.append(("dqn_train", args, words, name))
    cases.append(("summarize_runs", ["/nonexistent/runs"], ["folder=", "/nonexistent/runs", "metrics.json"], "missing_folder"))
    cases.append(("planner_agreement", ["{NOWHERE}"], ["{NOWHERE}", "does not exist"],
                  "missing_checkpoint"))
    cases.append(("planner_agreement", [NAVIGATOR, "--scenarios", "0"], ["--scenarios=0", ">= 1"], "scenarios_zero"))
    cases.append(("ddpg_compare", ["{NOWHERE}"], ["{NOWHERE}", "does not exist"], "missing_checkpoint"))
    cases.append(("ddpg_compare", ["{NOWHERE}", "seeds=0"], ["seeds=0", ">= 1"], "seeds_zero"))
    cases.append(("ship_flight_bounds", ["presets=[nosuch]"], ["presets=[nosuch]", "'nosuch'", "allowed"], "unknown_preset"))
    cases.append(("ship_flight_bounds", ["ranges=[0]"], ["ranges=[0]", "> 0"], "range_zero"))
    cases.append(("bound_gap", ["cells=0"], ["cells=0", "> 0"], "cells_zero"))
    cases.append(("bound_gap", ["range=3"], ["range=3", "unknown argument", "range_zones="], "unknown_key"))
    return [pytest.param(recipe, args, words, id=f"{recipe}-{name}") for recipe, args, words, name in cases]


ARGPARSE = {"summarize_runs", "planner_agreement", "ship_flight_bounds", "ddpg_compare", "bound_gap"}  # main(argv)
_MODULES: dict[str, object] = {}


def _recipe(name: str):
    if name == "ddpg_compare":  # python -m uav_torchrl.ddpg.compare
        return importlib.import_module("uav_torchrl.ddpg.compare")
    if name not in _MODULES:
        spec = importlib.util.spec_from_file_location(f"recipe_{name}", ROOT / "recipes" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        if hasattr(module.main, "__wrapped__"):  # @hydra.main: find configs/ from the file, as when run as a script
            module.main.__wrapped__.__module__ = "__main__"
        _MODULES[name] = module
    return _MODULES[name]


def _fill(text: str, values: dict[str, str]) -> str:
    for key, value in values.items():
        text = text.replace("{" + key + "}", value)
    return text


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    return lines[0]


@pytest.mark.parametrize("recipe, args, words", _cases())
def test_bad_input_is_one_line_and_exit_2(recipe, args, words, plans, tmp_path, monkeypatch, capsys):
    values = {**plans, "tmp": str(tmp_path), "NOWHERE": NOWHERE}
    args, words = [_fill(a, values) for a in args], [_fill(w, values) for w in words]
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    monkeypatch.chdir(tmp_path)  # anything a recipe would write lands here
    module = _recipe(recipe)
    GlobalHydra.instance().clear()
    start = time.perf_counter()
    with pytest.raises(SystemExit) as stop:
        if recipe in ARGPARSE:
            run_or_exit(module.main, args)
        else:
            run_dir = [] if recipe == "bench_train" else [f"hydra.run.dir={tmp_path}/run"]
            monkeypatch.setattr(sys, "argv", [f"{recipe}.py", *args, *run_dir])
            run_or_exit(module.main)
    elapsed = time.perf_counter() - start
    GlobalHydra.instance().clear()
    line = _one_error_line(capsys.readouterr().err)
    assert stop.value.code == 2, line
    for word in words:
        assert word in line, (word, line)
    assert elapsed < SLOW_S, f"the error came after {elapsed:.0f} s: {line}"
    assert not (tmp_path / "run").exists()  # Hydra's run folder of a refused run is removed


def _run(*argv: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, *argv], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.slow  # 19 s: a recipe subprocess (make test-slow); the in-process cases above check the same exit code 2
def test_subprocess_exit_code_hydra_recipe(tmp_path):
    """A real process: evaluate.py seeds=0 exits 2 with one line and leaves no Hydra run folder."""
    out = _run("recipes/evaluate.py", "seeds=0", f"hydra.run.dir={tmp_path}/run")
    assert out.returncode == 2, out.stderr
    assert _one_error_line(out.stderr) == "error: seeds=0: must be >= 1"
    assert not (tmp_path / "run").exists()


def test_subprocess_exit_code_argparse_recipe():
    """An argparse recipe: a bad option value is one line and exit 2, before torch is imported."""
    out = _run("recipes/bench_floorplans.py", "--batch-size", "0")
    assert out.returncode == 2, out.stderr
    assert _one_error_line(out.stderr) == "error: --batch-size=0: must be >= 1"


def _figure_cases():
    cases = []
    for fig in FIGURES:
        for name, (args, words) in {**ENV_INPUTS, **SEEDS, **(POLICIES if fig in WITH_POLICIES else {})}.items():
            cases.append(pytest.param(fig, args, words, id=f"{fig}-{name}"))
        override, key = MISSING_CKPT[fig]
        cases.append(pytest.param(fig, [override], [key, NOWHERE], id=f"{fig}-missing_checkpoint"))
        cases.append(pytest.param(fig, [f"checkpoints={NAVIGATOR}"], ["checkpoints=", "mapping"], id=f"{fig}-checkpoints_string"))
    for fig in FIGURES[:4]:  # a checkpoint of another kind than its key names (issue 32)
        cases.append(pytest.param(fig, [f"checkpoints.dqn={TEAM}"], ["checkpoints.dqn=", "team navigator", "checkpoints.team"],
                                  id=f"{fig}-team_as_dqn"))
        cases.append(pytest.param(fig, [f"checkpoints.team=[{NAVIGATOR}]"], ["checkpoints.team=", "DQN", "checkpoints.dqn"],
                                  id=f"{fig}-dqn_as_team"))
    return cases


@functools.lru_cache(maxsize=None)
def _figure_config(name: str):
    from hydra import compose, initialize_config_dir

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(ROOT / "configs" / "recipe"), version_base="1.3"):
        return compose(name)


@pytest.mark.parametrize("figure, args, words", _figure_cases())
def test_figure_inputs_are_checked_first(figure, args, words, plans):
    """Every bad input against every figure recipe: F.resolve (the start of F.setup, before any
    training) refuses it in one line naming the key and the value."""
    from omegaconf import OmegaConf

    from uav_torchrl import figures as F
    from uav_torchrl.cli import error_line

    values = {**plans, "NOWHERE": NOWHERE}
    args, words = [_fill(a, values) for a in args], [_fill(w, values) for w in words]
    cfg = OmegaConf.merge(_figure_config(figure), OmegaConf.from_dotlist(args))
    with pytest.raises(ValueError) as refused:
        F.resolve(cfg, overrides=args, log=lambda *_: None)
    line = error_line(refused.value)
    assert "\n" not in line
    for word in words:
        assert word in line, (word, line)


@pytest.mark.parametrize("figure", sorted(WITH_POLICIES))
def test_figure_reads_one_policy_name_as_one_policy(figure):
    """policies=lloyd is the method lloyd (not l, l, o, y, d); policies=lloid is refused naming it."""
    from omegaconf import OmegaConf

    from uav_torchrl import figures as F

    cfg = F.resolve(OmegaConf.merge(_figure_config(figure), OmegaConf.from_dotlist(["policies=lloyd"])),
                    overrides=["policies=lloyd"], log=lambda *_: None)
    assert list(cfg.policies) == ["lloyd"]
    with pytest.raises(ValueError, match="unknown policy 'lloid'"):
        F.resolve(OmegaConf.merge(_figure_config(figure), OmegaConf.from_dotlist(["policies=lloid"])),
                  overrides=["policies=lloid"], log=lambda *_: None)


@pytest.mark.parametrize("figure", FIGURES)
def test_figure_defaults_pass_the_checks(figure):
    """The checks refuse only bad input: each figure recipe's own config (and its quick profile) passes."""
    from omegaconf import OmegaConf

    from uav_torchrl import figures as F

    for quick in ("false", "true"):
        cfg = OmegaConf.merge(_figure_config(figure), OmegaConf.from_dotlist([f"quick={quick}"]))
        assert F.resolve(cfg, overrides=[f"quick={quick}"], log=lambda *_: None).seeds >= 1


def test_hydras_advice_to_add_an_unknown_top_level_key_is_replaced():
    """A mistyped top-level key: Hydra's '+key=value' advice would add a key nothing reads."""
    from omegaconf.errors import ConfigKeyError

    from uav_torchrl.cli import error_line

    exc = ValueError("Could not override 'sede'.\nTo append to your config use +sede=3")
    exc.__cause__ = ConfigKeyError("Key 'sede' is not in struct")
    assert error_line(exc) == "error: sede=3: not a key of this recipe (a typo? + would add a key that nothing reads)"
    dotted = ValueError("Could not override 'a.b'.\nTo append to your config use +a.b=3")
    assert error_line(dotted).startswith("error: Could not override 'a.b'.")

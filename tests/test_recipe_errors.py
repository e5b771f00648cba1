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
    cases.append(("evaluate", ["env=nosuch"], ["env/nosuch", "Available options"], "unknown_preset"))  # Hydra's own error
    cases.append(("evaluate", ["policies=[dqn]", f"checkpoints.dqn={NAVIGATOR}", "env.observation=rss"],
                  ["observation", "'local'", "'rss'"], "navigator_rss"))
    render = [f"checkpoint={NAVIGATOR}", "out={tmp}/x.gif"]
    for name, (args, words) in ENV_INPUTS.items():
        cases.append(("render_episode", render + args, words, name))
    cases.append(("render_episode", ["checkpoint={NOWHERE}"], ["{NOWHERE}", "does not exist"],
                  "missing_checkpoint"))
    cases.append(("render_episode", render + ["env.observation=rss"], ["observation", "'local'", "'rss'"], "navigator_rss"))
    for fig in FIGURES:  # the whole path of each figure recipe; every input: test_figure_inputs_are_checked_first
        override, key = MISSING_CKPT[fig]
        cases.append((fig, [override], [key, NOWHERE], "missing_checkpoint"))
        cases.append((fig, SEEDS["seeds_zero"][0], SEEDS["seeds_zero"][1], "seeds_zero"))
    for name in ("wall_outside", "negative_uavs"):
        args, words = ENV_INPUTS[name]
        cases.append(("ddpg_ec3_train", args, words, name))
        cases.append(("bench_train", ["frames=1", *args], words, name))
    cases.append(("bench_train", ["frames=0"], ["frames=0", ">= 1"], "frames_zero"))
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


@pytest.mark.parametrize("figure", FIGURES)
def test_figure_defaults_pass_the_checks(figure):
    """The checks refuse only bad input: each figure recipe's own config (and its quick profile) passes."""
    from omegaconf import OmegaConf

    from uav_torchrl import figures as F

    for quick in ("false", "true"):
        cfg = OmegaConf.merge(_figure_config(figure), OmegaConf.from_dotlist([f"quick={quick}"]))
        assert F.resolve(cfg, overrides=[f"quick={quick}"], log=lambda *_: None).seeds >= 1

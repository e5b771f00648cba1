"""Names and a new user's frictions in evaluate / render (issue 32): the team navigator is ``team``,
``dqn`` a Q-network; intervals of non-negative quantities are clipped at 0; one seed says so; the
solver's C-level log goes to a file; render plays evaluate's episode of a seed."""

from __future__ import annotations

import importlib.util
import math
import os
import sys
from pathlib import Path

import pytest

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.evaluation import (
    checkpoint_kind,
    clipped_at_zero,
    evaluate_policy,
    interval_text,
    mean_ci,
    seeded_episode,
    solver_log,
    summarize,
)

ROOT = Path(__file__).resolve().parents[1]
TEAM = str(ROOT / "checkpoints" / "team_navigator_paper_hall.pt")
NAVIGATOR = str(ROOT / "checkpoints" / "navigator_paper_hall.pt")


def _evaluate_recipe():
    spec = importlib.util.spec_from_file_location("recipe_evaluate_names", ROOT / "recipes" / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_checkpoint_kind_tells_team_from_dqn_from_ddpg():
    """model_cfg name "team" is the team navigator; algorithm "drl_ec3" DDPG; any other Q-network is dqn."""
    from uav_torchrl.training import load_checkpoint

    assert checkpoint_kind(load_checkpoint(TEAM)) == "team"
    assert checkpoint_kind(load_checkpoint(NAVIGATOR)) == "dqn"
    assert checkpoint_kind({"model_cfg": {"name": "paper"}}) == "dqn"
    assert checkpoint_kind({"model_cfg": {}}) == "dqn"
    assert checkpoint_kind({"algorithm": "drl_ec3", "model_cfg": {"hidden": [64]}}) == "drl_ec3"


def test_intervals_of_non_negative_metrics_are_clipped_at_zero():
    """Values 0, 0, 0.03: mean 0.01, s = 0.01732, half width t_{0.975,2} * s / sqrt(3) = 4.3027 * 0.01 =
    0.043 > mean: the t interval goes below 0; a coverage score cannot, so ci_low is 0 and it says so.
    A reward (may be negative) keeps its interval as it is."""
    values = [0.0, 0.0, 0.03]
    raw = mean_ci(values)
    assert raw["ci_low"] == pytest.approx(0.01 - 0.0430265, abs=1e-5)
    got = summarize({"coverage_score": values, "episode_reward_paper": values})
    assert got["coverage_score"]["ci_low"] == 0.0 and got["coverage_score"]["clipped"]
    assert got["coverage_score"]["ci_high"] == pytest.approx(0.01 + 0.0430265, abs=1e-5)
    assert got["episode_reward_paper"]["ci_low"] == pytest.approx(raw["ci_low"])
    assert interval_text(got["coverage_score"]) == "0.010 (0 to 0.053)"
    assert not clipped_at_zero(mean_ci([1.0, 1.1, 1.2]))["clipped"]  # 1.1 ± 0.248 lies above 0: left alone
    assert not clipped_at_zero(mean_ci([0.5]))["clipped"]  # one value: no interval to clip


def test_error_bars_and_note_for_one_seed_and_for_clipped_intervals():
    """The plot's bars: (mean - ci_low, ci_high - mean), so a clipped bar stops at 0; none for one seed,
    and the title says there is no interval."""
    ev = _evaluate_recipe()
    stats = summarize({"crash_rate": [0.0, 0.0, 0.03]})["crash_rate"]
    below, above = ev.error_bar(stats)
    assert below == pytest.approx(0.01) and stats["mean"] - below == 0.0
    assert above == pytest.approx(0.0430265, abs=1e-5)
    assert ev.error_bar(summarize({"crash_rate": [0.1]})["crash_rate"]) == (0.0, 0.0)
    assert "1 seed" in ev.interval_note(1, 0.95) and "interval" in ev.interval_note(1, 0.95)
    assert "5 seeds" in ev.interval_note(5, 0.95) and "clipped at 0" in ev.interval_note(5, 0.95)
    assert "convergence_steps" not in ev.PLOTTED and "convergence_time_s" in ev.PLOTTED  # drawn once


def test_policy_names_reads_one_name_as_one_policy():
    ev = _evaluate_recipe()
    assert ev.policy_names("lloyd") == ["lloyd"]
    assert ev.policy_names(["team", "lloyd"]) == ["team", "lloyd"]


def test_solver_log_takes_c_level_stdout_into_the_file(tmp_path, capfd):
    """What C code writes on file descriptor 1 (as HiGHS does) lands in the log, not on the screen."""
    log = tmp_path / "solver.log"
    with solver_log(log):
        os.write(1, b"Running HiGHS (a C-level line)\n")
    os.write(1, b"after\n")
    assert "HiGHS" not in capfd.readouterr().out
    assert log.read_text() == "Running HiGHS (a C-level line)\n"


def test_solver_log_takes_highs_output(tmp_path, capfd):
    """SciPy's HiGHS with disp=True (a 2-variable LP): its log is in the file and not on the screen."""
    from scipy.optimize import linprog

    log = tmp_path / "solver.log"
    with solver_log(log):
        res = linprog([1.0, 1.0], A_ub=[[-1.0, -1.0]], b_ub=[-1.0], method="highs-ipm", options={"disp": True})
    assert res.fun == pytest.approx(1.0)  # min x + y subject to x + y >= 1, x, y >= 0
    assert "HiGHS" in log.read_text()
    assert "HiGHS" not in capfd.readouterr().out


def test_render_and_evaluate_play_the_same_episode_of_a_seed():
    """The team navigator draws random tie-breaks from its own generator: seeded_episode reseeds it with
    the seed as evaluate_policy does, so a fresh env + policy gives evaluate's score to the digit (the
    unseeded policy, render's old path, plays another episode)."""
    from uav_torchrl.training import load_policy

    config = UAVEnvConfig.paper(num_uavs=8, episode_steps=40)
    seed = 100000
    env = UAVNavigationEnv(config, num_envs=1, seed=seed)
    rendered = float(seeded_episode(load_policy(TEAM, env), env, seed)["coverage_score"][0])
    env = UAVNavigationEnv(config, num_envs=1, seed=seed)
    evaluated = evaluate_policy(load_policy(TEAM, env), config, [seed])["mean"]["coverage_score"]
    assert rendered == evaluated
    assert 0.0 < rendered < 1.0 and math.isfinite(rendered)


def test_summarize_runs_names_each_runs_policy(tmp_path):
    """One row per (policy, loss, observation): the team navigator's runs are `team` (model.name in the
    run's config.yaml), the paper network's `dqn`; coverage 0.30 and 0.40 give 0.350 ± 0.071
    (sample std sqrt(0.005))."""
    import json

    spec = importlib.util.spec_from_file_location("recipe_summarize_runs", ROOT / "recipes" / "summarize_runs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    runs = {"team_s0": ("team", "mappo", 0, 0.30), "team_s1": ("team", "mappo", 1, 0.40), "dqn_s0": ("paper", "dqn", 0, 0.2),
            "nav_s0": ("navigator", "dqn", 0, 0.33)}
    for name, (model, loss, seed, cov) in runs.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.yaml").write_text(f"model:\n  name: {model}\nseed: {seed}\n")
        (tmp_path / name / "metrics.json").write_text(json.dumps(
            {"loss": loss, "observation": "rss", "seed": seed, "coverage_score": cov, "fairness": 0.5,
             "episode_reward": 1.0, "crash_rate": 0.0, "train_time_s": 10.0}))
    table = module.summarize(tmp_path).splitlines()
    assert table[0].startswith("| policy | loss | observation |")
    assert [row.split(" | ")[0] for row in table[2:]] == ["| dqn", "| navigator", "| team"]
    assert table[4].startswith("| team | mappo | rss | 0,1 | 0.350 ± 0.071 |")


def test_evaluate_names_the_team_and_keeps_the_solver_log_off_the_screen(tmp_path, monkeypatch, capfd):
    """evaluate.py policies=[team,lloyd] 'checkpoints={team: PATH}' on a tiny hall whose flight-aware
    bound is solved (not shipped): the rows are named team, HiGHS's log lands in the run folder's
    solver.log and not on the screen, and one seed says it has no interval."""
    import csv

    from hydra.core.global_hydra import GlobalHydra

    from uav_torchrl.cli import run_or_exit

    module = _evaluate_recipe()
    module.main.__wrapped__.__module__ = "__main__"  # find configs/ from the file, as when run as a script
    run = tmp_path / "run"
    argv = ["evaluate.py", "policies=[team,lloyd]", f"checkpoints={{team: {TEAM}}}", "seeds=1", "env=small",
            "env.grid_size=8", "env.episode_steps=20", "env.num_uavs=3", "upper_bound=false",
            f"+flight_bound_options.cache_dir={tmp_path / 'cache'}", "+flight_bound_options.method=highs",
            f"hydra.run.dir={run}"]  # method=highs: the exact LP by SciPy's HiGHS, which logs
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    GlobalHydra.instance().clear()
    try:
        run_or_exit(module.main)
    finally:
        GlobalHydra.instance().clear()
    screen = capfd.readouterr()
    assert "Running HiGHS" not in screen.out + screen.err  # the solver's banner, first of its ~20 lines
    assert "Running HiGHS" in (run / "solver.log").read_text()
    assert f"solver log (HiGHS): {run / 'solver.log'}" in screen.out
    with open(run / "evaluation.csv") as fh:
        assert [row["policy"] for row in csv.DictReader(fh)] == ["team", "lloyd"]
    assert "1 seed: no confidence interval" in (run / "evaluation.md").read_text()


def test_training_record_of_a_run_folder_reads_its_checkpoint_and_metrics(tmp_path):
    """checkpoints={team: RUN} (a run folder): the record hashes RUN/checkpoint.pt and reads RUN/metrics.json."""
    import hashlib
    import json
    import shutil

    shutil.copy(TEAM, tmp_path / "checkpoint.pt")
    (tmp_path / "metrics.json").write_text(json.dumps({"episode_reward": 12.5, "coverage_score": 0.25}))
    for given in (str(tmp_path), str(tmp_path / "checkpoint.pt")):
        record = _evaluate_recipe().training_record(given)
        assert record["sha256"] == hashlib.sha256(Path(TEAM).read_bytes()).hexdigest()
        assert record["training_episode_reward"] == 12.5 and record["training_coverage_score"] == 0.25
        assert record["training_reward"] == "coverage"  # the shipped team navigator trained on env.reward=coverage

"""The evaluation harness: t confidence intervals, convergence time, reproducibility per seed."""

import math

import pytest
import torch
from tensordict.nn import TensorDictModuleBase

from uav_torchrl.envs import UAVEnvConfig
from uav_torchrl.evaluation import METRICS, convergence_step, evaluate_policy, mean_ci, t_quantile

SMALL = UAVEnvConfig.paper(num_uavs=4, num_antennas=16, speed_kmh=36.0, episode_steps=20)


class Hover(TensorDictModuleBase):
    in_keys = [("agents", "position_m")]
    out_keys = [("agents", "action")]

    def forward(self, td):
        td.set(("agents", "action"), torch.zeros(td["agents", "position_m"].shape[:-1], dtype=torch.long))
        return td


@pytest.mark.parametrize(
    "p, dof, expected",  # Student t tables
    [(0.975, 1, 12.7062), (0.975, 4, 2.7764), (0.975, 9, 2.2622), (0.995, 30, 2.7500), (0.95, 2, 2.9200)],
)
def test_t_quantile_matches_tables(p, dof, expected):
    assert t_quantile(p, dof) == pytest.approx(expected, abs=1e-4)
    assert t_quantile(1 - p, dof) == pytest.approx(-expected, abs=1e-4)


def test_confidence_interval_hand_computed():
    # x = 1..5: mean 3, s^2 = 10 / 4 = 2.5, half width = t_{0.975,4} * sqrt(2.5 / 5) = 2.776445 * 0.7071068
    ci = mean_ci([1.0, 2.0, 3.0, 4.0, 5.0])
    assert ci["mean"] == pytest.approx(3.0)
    assert ci["std"] == pytest.approx(math.sqrt(2.5))
    assert ci["half_width"] == pytest.approx(1.963243, abs=1e-5)
    assert ci["ci_low"] == pytest.approx(3.0 - 1.963243, abs=1e-5)
    assert ci["ci_high"] == pytest.approx(3.0 + 1.963243, abs=1e-5)
    # two values 0 and 2: mean 1, s = sqrt(2), half = 12.7062 * sqrt(2) / sqrt(2)
    assert mean_ci([0.0, 2.0])["half_width"] == pytest.approx(12.7062, abs=1e-4)
    # constant values: zero-width interval
    assert mean_ci([0.5, 0.5, 0.5])["half_width"] == 0.0


def test_convergence_step_hand_built_curves():
    # T = 10, tail = 1 slot: final = 0.6; slots 4.. lie within 0.02 (0.58 and 0.61 included), slot 3 does not
    curve = [0.0, 0.2, 0.4, 0.5, 0.61, 0.58, 0.6, 0.6, 0.6, 0.6, 0.6]
    assert convergence_step(curve) == 4
    # an overshoot at slot 6 (0.7) that comes back: convergence only after it
    curve = [0.0, 0.2, 0.4, 0.5, 0.6, 0.6, 0.7, 0.6, 0.6, 0.6, 0.6]
    assert convergence_step(curve) == 7
    # T = 20 (slots 0..20), tail = ceil(0.1 * 20) = 2 slots: (0.53 + 0.50) / 2 = 0.515; slot 19 (0.53)
    # is within 0.02 of it, slot 18 (0.40) is not
    curve = [0.1 * min(t, 4) for t in range(18)] + [0.40, 0.53, 0.50]
    assert convergence_step(curve) == 19
    # flat from the reset on: converged at 0
    assert convergence_step([0.3] * 11) == 0
    # still climbing at the end: the last slot is outside the band -> reported as T
    assert convergence_step([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0], tail=0.3) == 10


def test_evaluate_policy_hover_and_seed_reproducibility():
    both = evaluate_policy(Hover(), SMALL, [1, 3])
    alone = evaluate_policy(Hover(), SMALL, [3])
    assert set(both["per_seed"]) == set(METRICS)
    for name in METRICS:
        assert both["per_seed"][name][1] == pytest.approx(alone["per_seed"][name][0], rel=1e-6, abs=1e-9)
        assert both["mean"][name] == pytest.approx(sum(both["per_seed"][name]) / 2)
    assert both["per_seed"]["energy_m"] == [0.0, 0.0]  # hovering flies nothing
    assert both["per_seed"]["crash_rate"] == [0.0, 0.0]
    # hovering UAVs keep the same zones: coverage score > 0 next to the base stations
    assert all(0.0 < v <= 1.0 for v in both["per_seed"]["coverage_score"])
    s = both["summary"]["coverage_score"]
    assert s["ci_low"] <= s["mean"] <= s["ci_high"] and s["n"] == 2


@pytest.mark.slow  # 10 s: a recipe subprocess (make test-slow)
def test_evaluate_recipe_names_its_reward_and_reports_the_training_reward(tmp_path):
    """`recipes/evaluate.py policies=[random,dqn] checkpoints={dqn: PATH} env=small env.<field>=...`:
    the per-seed reward column is episode_reward_<env.reward> (here the paper's), and the DQN's
    own training reward and final episode_reward (its metrics.json) are reported beside it."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    from uav_torchrl.training import register_configs, train

    root = Path(__file__).resolve().parents[1]
    register_configs()
    with initialize_config_dir(config_dir=str(root / "configs"), version_base="1.3"):
        cfg = compose("dqn_train", overrides=[
            "env=small", "env.episode_steps=20", "collector.num_envs=8", "collector.frames_per_batch=64",
            "collector.total_frames=128", "collector.learning_starts=64", "optim.num_updates=2",
            "buffer.size=500", "buffer.batch_size=16", "eval.num_seeds=1", "eval.final_episodes=1", "logger=none"])
    trained = train(cfg, str(tmp_path / "dqn"), progress=False)
    ckpt = tmp_path / "dqn" / "checkpoint.pt"
    env = {**os.environ, "PYTHONPATH": str(root), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(root / "recipes" / "evaluate.py"), "policies=[random,dqn]", f"checkpoints={{dqn: {ckpt}}}",
         "env=small", "env.episode_steps=20", "seeds=2", "upper_bound=false", f"hydra.run.dir={tmp_path / 'eval'}"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((tmp_path / "eval" / "evaluation.json").read_text())
    assert "episode_reward_paper" in report["policies"]["dqn"] and "episode_reward" not in report["policies"]["dqn"]
    assert (tmp_path / "eval" / "evaluation.csv").read_text().splitlines()[0].split(",").count("episode_reward_paper") == 1
    record = report["checkpoints"]["dqn"]
    assert record["training_reward"] == "coverage"
    assert record["training_episode_reward"] == pytest.approx(trained["episode_reward"])
    assert "trained with env.reward='coverage', episode_reward = " in proc.stdout


def test_interval_text_says_n_for_one_seed():
    """One seed has no interval: the text says n = 1 (not "± nan"); two seeds 1 and 3: mean 2,
    s = sqrt(2), half width t_{0.975, 1} * s / sqrt(2) = 12.706."""
    from uav_torchrl.evaluation import interval_text

    assert interval_text(mean_ci([0.25])) == "0.250 (n = 1)"
    assert interval_text(mean_ci([1.0, 3.0]), digits=2) == "2.00 ± 12.71"


def test_policy_config_takes_the_checkpoints_inputs_unless_set():
    """A learned policy's inputs come from its checkpoint's env config, except the fields the
    command line set; the scenario fields (here num_uavs) stay the evaluation's."""
    from uav_torchrl.evaluation import POLICY_INPUTS, policy_config

    trained = UAVEnvConfig.paper(observation="local", view_size=11, coarse_view_size=7, num_uavs=8).to_dict()
    here = UAVEnvConfig.paper(num_uavs=16)
    got = policy_config(here, trained, POLICY_INPUTS["dqn"])
    assert (got.observation, got.view_size, got.coarse_view_size, got.num_uavs) == ("local", 11, 7, 16)
    kept = policy_config(here, trained, POLICY_INPUTS["dqn"], explicit={"observation", "coarse_view_size"})
    assert (kept.observation, kept.coarse_view_size, kept.view_size) == ("rss", 9, 11)

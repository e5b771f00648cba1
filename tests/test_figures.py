"""Figure recipes in quick mode: each writes its PNG, CSV and JSON, and the CSV holds what the plot needs.

Every recipe runs as a subprocess, the way a user runs it (`python recipes/<name>.py quick=true
hydra.run.dir=...`), with one checkpoint cache for the whole module so the tiny quick DQN is
trained once and reused (which also exercises the checkpoint cache). Besides the file contract,
each test checks numbers against the physics or the definitions rather than the code's own
output: a UAV moves at most speed x dt per decision, a convergence time in seconds is the
convergence step count times dt, ranges in metres are zone widths times 15.625 m, bands contain
their means, coverage scores lie in [0, 1].
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from uav_torchrl import figures as F

ROOT = Path(__file__).resolve().parents[1]
ZONE_M = 500.0 / 32


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("figure_cache")


def run_recipe(name: str, out: Path, cache: Path, *extra: str) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "HYDRA_FULL_ERROR": "1"}
    cmd = [sys.executable, str(ROOT / "recipes" / f"{name}.py"), "quick=true", f"hydra.run.dir={out}",
           f"cache_dir={cache}", *extra]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for ext in ("png", "csv", "json"):
        path = out / f"{name}.{ext}"
        assert path.is_file() and path.stat().st_size > 0, f"{path} missing"
    assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = json.loads((out / f"{name}.json").read_text())
    for key in ("config", "seeds", "versions", "wall_time_s"):
        assert key in report, key
    assert report["quick"] is True and report["config"]["quick"] is True
    assert report["versions"]["torch"] and report["wall_time_s"] > 0
    with open(out / f"{name}.csv") as fh:
        report["rows"] = list(csv.DictReader(fh))
    return report


def recipe_table(name: str, out: Path, cache: Path, *extra: str) -> tuple[dict, dict, list[dict]]:
    """run_recipe's report, its resolved config and its CSV rows."""
    r = run_recipe(name, out, cache, *extra)
    return r, r["config"], r["rows"]


def num(row: dict, key: str) -> float:
    return float(row[key]) if row[key] != "" else math.nan


def check_band(row: dict, prefix: str, low: float = 0.0, high: float = 1.0) -> None:
    m, lo, hi = num(row, f"{prefix}_mean"), num(row, f"{prefix}_ci_low"), num(row, f"{prefix}_ci_high")
    assert lo - 1e-9 <= m <= hi + 1e-9, row
    assert low - 1e-9 <= m <= high + 1e-9, row


@pytest.mark.slow  # 34 s: a figure recipe subprocess that trains the quick DQN (make test-slow)
def test_fig2a_coverage_vs_range(tmp_path, cache):
    """Two seeds (quick=true keeps the command line's seeds=2), so the bands are real intervals;
    Lloyd's coverage at one range is recomputed here with evaluate_policy on the same seeds."""
    from uav_torchrl.baselines import make_baseline
    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.evaluation import evaluate_policy

    r = run_recipe("fig2a_coverage_vs_range", tmp_path, cache, "seeds=2", "policies=[random,lloyd]", "upper_bound=true")
    cfg, rows = r["config"], r["rows"]
    assert cfg["seeds"] == 2 and len(r["seeds"]) == 2
    methods = set(cfg["policies"]) | {"upper_bound", "flight_bound"}  # quick mode leaves upper_bound out unless asked
    assert {row["method"] for row in rows} == methods
    assert len(rows) == len(methods) * len(cfg["ranges_zones"])  # one point per method and range
    for row in rows:
        assert num(row, "range_m") == pytest.approx(num(row, "range_zones") * ZONE_M)
        check_band(row, "coverage")
    # the coverage of a static placement cannot shrink when every disk grows (same seed, same placement rule)
    ub = sorted((num(x, "range_zones"), num(x, "coverage_mean")) for x in rows if x["method"] == "upper_bound")
    assert ub[-1][1] >= ub[0][1]
    # the flight-aware bound lies above every method at every range, and cannot shrink as the range grows
    fb = {num(x, "range_zones"): num(x, "coverage_mean") for x in rows if x["method"] == "flight_bound"}
    for row in rows:
        if row["method"] not in ("upper_bound", "flight_bound"):
            assert num(row, "coverage_mean") <= fb[num(row, "range_zones")] + 1e-9, row
    by_range = [fb[k] for k in sorted(fb)]
    assert all(b >= a - 1e-9 for a, b in zip(by_range, by_range[1:]))
    assert r["drl_ec3_status"].startswith("missing")
    # at least one band is a real interval (two replicates that differ)
    assert any(num(x, "coverage_ci_low") < num(x, "coverage_mean") < num(x, "coverage_ci_high") for x in rows)
    # Lloyd at the middle range, by hand: replicate i evaluates on seed 300000 + 1000 i (one episode each)
    r_c = float(cfg["ranges_zones"][1])
    row = next(x for x in rows if x["method"] == "lloyd" and num(x, "range_zones") == pytest.approx(r_c))
    base = UAVEnvConfig(**r["env_config"])
    config = base.replace(coverage_range_m=r_c * base.zone_m)
    by_seed = [evaluate_policy(make_baseline("lloyd", UAVNavigationEnv(config, num_envs=1, seed=s)), config, [s])
               ["mean"]["coverage_score"] for s in (300000, 301000)]
    assert num(row, "coverage_mean") == pytest.approx(sum(by_seed) / 2, abs=1e-6)


@pytest.mark.slow  # 21 s: a figure recipe subprocess (make test-slow)
def test_fig2a_reuses_given_checkpoints(tmp_path, cache):
    """checkpoints={dqn: PATH}: the recipe evaluates that checkpoint and trains nothing."""
    given = sorted(cache.glob("dqn_*/checkpoint.pt"))
    if not given:  # run alone: make one with the quick DQN of fig2b
        run_recipe("fig2b_reward_vs_epoch", tmp_path / "make", cache)
        given = sorted(cache.glob("dqn_*/checkpoint.pt"))
    empty = tmp_path / "empty_cache"
    r = run_recipe("fig2a_coverage_vs_range", tmp_path / "out", empty, f"checkpoints={{dqn: {given[0]}}}",
                   "policies=[dqn,random]", "ranges_zones=[2.0]", "upper_bound=false", "flight_bound=false")
    assert r["dqn_checkpoints"] == [F.repo_relative(given[0])]  # relative to the repository, with its hash
    assert r["checkpoint_sha256"][F.repo_relative(given[0])] == hashlib.sha256(given[0].read_bytes()).hexdigest()
    assert not empty.exists() or not any(empty.iterdir())
    assert {row["method"] for row in r["rows"]} == {"dqn", "random"}


@pytest.mark.slow  # 10 s: a figure recipe subprocess (make test-slow)
def test_fig2a_draws_the_given_navigator_in_its_own_observation(tmp_path):
    """checkpoints={navigator: PATH}: the shipped navigator is evaluated on the figure's env with its
    egocentric views; its coverage equals a hand-built evaluation (paper preset, observation=local)."""
    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.evaluation import evaluate_policy
    from uav_torchrl.policies import load_policy

    shipped = ROOT / "checkpoints" / "navigator_paper_hall.pt"
    empty = tmp_path / "empty_cache"
    r = run_recipe("fig2a_coverage_vs_range", tmp_path / "out", empty, f"checkpoints={{navigator: {shipped}}}",
                   "policies=[navigator]", "ranges_zones=[3.0]", "upper_bound=false", "flight_bound=false")
    assert r["navigator_checkpoints"] == ["checkpoints/navigator_paper_hall.pt"] and not empty.exists()
    (row,) = r["rows"]
    config = UAVEnvConfig.paper(episode_steps=30, observation="local", coverage_range_m=3.0 * ZONE_M)
    policy = load_policy(str(shipped), UAVNavigationEnv(config, num_envs=1, seed=0))
    expected = evaluate_policy(policy, config, seeds=[300000])["mean"]["coverage_score"]
    assert row["method"] == "navigator" and num(row, "coverage_mean") == pytest.approx(expected, abs=1e-6)


def test_fig2a_draws_the_given_team_navigator_on_the_plain_env(tmp_path):
    """checkpoints={team: RUN/checkpoint.pt}: the figure draws the policy that run selected (its
    best_policy.pt), on the figure's own env (goals turned into moves inside the policy), and its
    coverage equals a hand-built evaluation of that file on the paper preset."""
    import shutil

    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.evaluation import evaluate_policy
    from uav_torchrl.policies import load_policy

    run = tmp_path / "run"
    run.mkdir()
    shutil.copy(ROOT / "checkpoints" / "team_navigator_paper_hall.pt", run / "best_policy.pt")
    (run / "checkpoint.pt").write_bytes(b"")  # the run's last state: not the policy it delivers
    (run / "metrics.json").write_text(json.dumps({"selected": {"file": "best_policy.pt", "frames": 0}}))
    empty = tmp_path / "empty_cache"
    r = run_recipe("fig2a_coverage_vs_range", tmp_path / "out", empty, f"checkpoints={{team: {run / 'checkpoint.pt'}}}",
                   "policies=[team]", "ranges_zones=[2.0]", "upper_bound=false", "flight_bound=false")
    assert r["team_checkpoints"] == [F.repo_relative(run / "best_policy.pt")] and not empty.exists()
    (row,) = r["rows"]
    config = UAVEnvConfig.paper(episode_steps=30, coverage_range_m=2.0 * ZONE_M)
    policy = load_policy(str(run / "best_policy.pt"), UAVNavigationEnv(config, num_envs=1, seed=0))
    expected = evaluate_policy(policy, config, seeds=[300000])["mean"]["coverage_score"]
    assert row["method"] == "team" and num(row, "coverage_mean") == pytest.approx(expected, abs=1e-6)


def test_fig2a_draws_a_certified_bound_even_when_its_solve_is_cut_short(tmp_path):
    """A Lagrangian solve stopped by its time limit still returns a bound (the multipliers it has):
    here the start, at most K c_max / M (32 UAVs, 14 zone centres per disk of 2 zone widths, 1,024
    zones), and above the policy's episode."""
    from uav_torchrl.baselines.flight_bound import max_zones_in_disk

    r = run_recipe("fig2a_coverage_vs_range", tmp_path / "out", tmp_path / "cache", "policies=[random]",
                   "ranges_zones=[2.0]", "upper_bound=false", "+flight_bound_options.time_limit_s=0.01")
    rows = {row["method"]: row for row in r["rows"]}
    assert max_zones_in_disk(2.0) == 14
    assert int(rows["flight_bound"]["n"]) == 1
    assert num(rows["random"], "coverage_mean") < num(rows["flight_bound"], "coverage_mean") <= 32 * 14 / 1024 + 1e-9


def test_fig2a_replot_redraws_a_csv_with_the_bound_at_every_range(tmp_path):
    """replot=CSV: the shipped figure's methods, as recorded (per-seed values unchanged), and the
    shipped flight-aware bound at each of the 7 ranges, above every method; nothing is evaluated."""
    shipped = ROOT / "docs" / "figures" / "fig2a_coverage_vs_range.csv"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "HYDRA_FULL_ERROR": "1"}
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "fig2a_coverage_vs_range.py"), f"replot={shipped}",
                           f"hydra.run.dir={out}", f"cache_dir={tmp_path / 'cache'}"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    with open(out / "fig2a_coverage_vs_range.csv") as fh:
        rows = list(csv.DictReader(fh))
    with open(shipped) as fh:
        before = {(x["method"], x["range_zones"]): x["per_seed"] for x in csv.DictReader(fh) if x["method"] != "flight_bound"}
    bound = {num(x, "range_zones"): num(x, "coverage_mean") for x in rows if x["method"] == "flight_bound"}
    assert sorted(bound) == [1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0] and not any(math.isnan(v) for v in bound.values())
    for row in rows:
        if row["method"] != "flight_bound":
            assert row["per_seed"] == before[(row["method"], row["range_zones"])]
            if row["method"] != "upper_bound":
                assert num(row, "coverage_mean") <= bound[num(row, "range_zones")], row
    assert not (tmp_path / "cache").exists()  # every bound was shipped: nothing solved


def test_selected_policy_is_the_kept_best_when_the_run_kept_one(tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"")
    assert F.selected_policy(str(tmp_path / "checkpoint.pt")) == str(tmp_path / "checkpoint.pt")  # no metrics.json
    (tmp_path / "metrics.json").write_text(json.dumps({"selected": {"file": "best_policy.pt", "frames": 64}}))
    assert F.selected_policy(str(tmp_path / "checkpoint.pt")) == str(tmp_path / "checkpoint.pt")  # file missing
    (tmp_path / "best_policy.pt").write_bytes(b"")
    assert F.selected_policy(str(tmp_path / "checkpoint.pt")) == str(tmp_path / "best_policy.pt")


@pytest.mark.slow  # 15 s: a figure recipe subprocess (make test-slow)
def test_fig2b_reward_vs_epoch(tmp_path, cache):
    r = run_recipe("fig2b_reward_vs_epoch", tmp_path, cache, "seeds=2")  # two DQNs: real bands
    rows = r["rows"]
    assert {row["method"] for row in rows} == {"dqn", "navigator", "team"}
    # the team navigator's MAPPO history records coverage, not reward: its coverage series only
    assert {row["series"] for row in rows if row["method"] == "team"} == {"train_coverage", "eval_coverage"}
    for method, runs in (("dqn", r["runs"]), ("navigator", r["navigator_runs"])):
        assert {"train_reward", "train_coverage", "eval_coverage"} <= {row["series"] for row in rows
                                                                       if row["method"] == method}
        run = runs[0]
        train = [row for row in rows if row["series"] == "train_reward" and row["method"] == method]
        # an epoch is one training episode; rounds of num_envs parallel episodes finish together
        assert len(train) == run["frames"] // (run["num_envs"] * run["episode_steps"])
        assert [num(x, "epoch") for x in train] == [run["num_envs"] * (i + 1) for i in range(len(train))]
    train = [row for row in rows if row["series"] == "train_reward" and row["method"] == "dqn"]
    for row in rows:
        assert num(row, "ci_low") <= num(row, "mean") <= num(row, "ci_high")
    assert len(r["runs"]) == 2 and any(num(row, "ci_low") < num(row, "ci_high") for row in train)


@pytest.mark.slow  # 10 s: a figure recipe subprocess (make test-slow)
def test_fig2c_trajectory(tmp_path, cache):
    r = run_recipe("fig2c_trajectory", tmp_path, cache)
    env, rows = r["env_config"], r["rows"]
    traj = [row for row in rows if row["panel"] == "trajectory"]
    K, T, dt = env["num_uavs"], env["episode_steps"], env["decision_interval_s"]
    learned = r["config"]["learned"]
    assert {row["method"] for row in traj} == set(learned) and len(traj) == len(learned) * K * (T + 1)
    step_m = env["speed_kmh"] / 3.6 * dt
    by_uav: dict[tuple[str, str], list[dict]] = {}
    for row in traj:
        by_uav.setdefault((row["method"], row["uav"]), []).append(row)
    for path in by_uav.values():
        path.sort(key=lambda x: int(x["step"]))
        assert num(path[0], "distance_from_start_m") == 0.0
        for a, b in zip(path, path[1:]):  # one decision moves a UAV at most speed x dt (4-neighbour moves)
            moved = math.hypot(num(b, "x_m") - num(a, "x_m"), num(b, "y_m") - num(a, "y_m"))
            assert moved <= step_m + 1e-3
            assert 0.0 <= num(b, "x_m") <= env["area_m"] and 0.0 <= num(b, "y_m") <= env["area_m"]
    for panel in ("distance", "coverage"):
        series = [row for row in rows if row["panel"] == panel]
        assert {row["method"] for row in series} == {*r["config"]["learned"], *r["config"]["compare"]}
        assert len(series) == len({row["method"] for row in series}) * (T + 1)
    cov = [num(row, "mean") for row in rows if row["panel"] == "coverage"]
    assert all(0.0 <= c <= 1.0 for c in cov)


def check_sweep(rows: list[dict], horizon_s: float) -> None:
    for row in rows:
        dt = num(row, "dt_s")
        # seconds = decisions x decision interval, and at most the simulated horizon
        assert num(row, "convergence_mean") == pytest.approx(num(row, "convergence_steps_mean") * dt, rel=1e-6, abs=1e-6)
        check_band(row, "convergence", 0.0, horizon_s)
        check_band(row, "coverage")


@pytest.mark.slow  # 12 s: a figure recipe subprocess (make test-slow)
def test_fig3a_convergence_vs_sampling(tmp_path, cache):
    r, cfg, rows = recipe_table("fig3a_convergence_vs_sampling", tmp_path, cache)
    assert {row["method"] for row in rows} == set(cfg["policies"])
    assert len(rows) == len(cfg["policies"]) * len(cfg["dts_s"])
    check_sweep(rows, cfg["horizon_s"])


@pytest.mark.slow  # 10 s: a figure recipe subprocess (make test-slow)
def test_fig3b_learning_rate(tmp_path, cache):
    r, cfg, rows = recipe_table("fig3b_learning_rate", tmp_path, cache)
    conv = [row for row in rows if row["series"] == "convergence"]
    assert {num(row, "learning_rate") for row in conv} == set(cfg["learning_rates"])
    assert len(conv) == len(cfg["learning_rates"]) * len(cfg["dts_s"])
    check_sweep(conv, cfg["horizon_s"])
    assert {num(row, "learning_rate") for row in rows if row["series"] == "learning_curve"} == set(cfg["learning_rates"])
    # each learning rate was trained with that learning rate
    from uav_torchrl.checkpoint import load_checkpoint

    for lr, paths in r["dqn_checkpoints"].items():
        assert load_checkpoint(str(ROOT / paths[0]))["cfg"]["optim"]["lr"] == pytest.approx(float(lr))


@pytest.mark.slow  # 10 s: a figure recipe subprocess (make test-slow)
def test_fig3c_uav_speed(tmp_path, cache):
    r, cfg, rows = recipe_table("fig3c_uav_speed", tmp_path, cache)
    assert {num(row, "speed_kmh") for row in rows} == set(cfg["speeds_kmh"])
    for row in rows:
        assert num(row, "step_length_m_at_1s") == pytest.approx(num(row, "speed_kmh") / 3.6)
    check_sweep(rows, cfg["horizon_s"])


@pytest.mark.slow  # 27 s: a figure recipe subprocess (make test-slow)
def test_ablation_losses(tmp_path, cache):
    r, cfg, rows = recipe_table("ablation_losses", tmp_path, cache)
    final = [row for row in rows if row["series"] == "final"]
    assert {(row["loss"], row["observation"]) for row in final} == {
        (loss, obs) for loss in cfg["losses"] for obs in cfg["observations"]}
    for row in final:
        check_band(row, "coverage")
    curves = [row for row in rows if row["series"] == "learning_curve"]
    assert {(row["loss"], row["observation"]) for row in curves} == {(row["loss"], row["observation"]) for row in final}
    # each run was trained with its own loss and observation
    from uav_torchrl.checkpoint import load_checkpoint

    for key, paths in r["dqn_checkpoints"].items():
        ck = load_checkpoint(str(ROOT / paths[0]))
        assert f"{ck['cfg']['loss']['name']}/{ck['env_config']['observation']}" == key


# ------------------------------------------------------------------ helpers, against hand-computed cases


def test_band_is_the_t_interval():
    b = F.band([1.0, 2.0, 3.0])  # mean 2, s = 1, t_{0.975, 2} = 4.302653
    assert b["mean"] == pytest.approx(2.0)
    assert b["ci_high"] - 2.0 == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)
    one = F.band([0.5])
    assert one["ci_low"] == one["ci_high"] == one["mean"] == 0.5 and one["n"] == 1
    # 1, 2, 3: 2 - 2.484 < 0; with floor 0 (a coverage score, a time) the band stops at 0, its top stays
    floored = F.band([1.0, 2.0, 3.0], floor=0.0)
    assert b["ci_low"] < 0.0 and floored["ci_low"] == 0.0 and floored["ci_high"] == b["ci_high"]
    assert F.band([10.0, 11.0, 12.0], floor=0.0)["ci_low"] == pytest.approx(11.0 - 4.302653 / math.sqrt(3), rel=1e-5)


def test_roughness_and_monotonicity():
    assert F.roughness([0.0, 1.0, 2.0, 3.0]) == 0.0
    assert F.roughness([0.0, 1.0, 0.0, 1.0]) == pytest.approx(2.0)
    assert F.monotone_violations([3.0, 2.0, 2.5, 1.0], increasing=False) == 1


def test_at_sampling_keeps_the_horizon():
    from uav_torchrl.envs import UAVEnvConfig

    for dt in (0.2, 0.5, 1.0, 2.0):
        c = F.at_sampling(UAVEnvConfig.paper(), dt, 200.0)
        assert c.episode_steps * c.decision_interval_s == pytest.approx(200.0)
        assert c.step_length_m == pytest.approx(10.0 / 3.6 * dt)


def test_cache_reuses_only_agreeing_runs(tmp_path):
    """A cached run is reused when the settings both configs have agree; a changed value is retrained."""
    from omegaconf import OmegaConf

    run = tmp_path / "dqn_x"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"x")
    (run / "metrics.json").write_text("{}")
    OmegaConf.save(OmegaConf.create({"optim": {"lr": 0.001}, "seed": 0, "logger": {"backend": "csv"}}), run / "config.yaml")
    newer = OmegaConf.create({"optim": {"lr": 0.001}, "seed": 0, "compile": False, "logger": {"backend": "none"}})
    assert F.cached_run(str(run), newer, log=lambda *_: None)  # a field added later, logger ignored
    assert F.find_cached(str(tmp_path), "dqn", newer, log=lambda *_: None) == str(run)
    other_lr = OmegaConf.create({"optim": {"lr": 0.01}, "seed": 0})
    assert not F.cached_run(str(run), other_lr, log=lambda *_: None)
    assert F.find_cached(str(tmp_path), "dqn", OmegaConf.create({"optim": {"lr": 0.001}, "seed": 1}),
                         log=lambda *_: None) is None


def _fake_train(cfg, run_dir, progress=False):
    """Stands in for the training loop: records the call, takes a while, writes a finished run."""
    import time

    from omegaconf import OmegaConf

    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(os.path.dirname(run_dir), f"call_{os.getpid()}"), "w"):
        pass
    time.sleep(1.0)
    OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"))
    Path(run_dir, "metrics.json").write_text("{}")
    Path(run_dir, "checkpoint.pt").write_bytes(b"x")


def test_parallel_recipes_train_a_cache_entry_once(tmp_path):
    """Two recipes asking for the same run at once (make -j2 figures): one trains, the other waits and reuses it."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    args = ("dqn", "dqn_train", _fake_train, ["collector.total_frames=1000"], 0, str(tmp_path), lambda *_: None)
    procs = [ctx.Process(target=F._train_cached, args=args) for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
    assert [p.exitcode for p in procs] == [0, 0]
    assert len(list(tmp_path.glob("call_*"))) == 1
    assert len([d for d in tmp_path.glob("dqn_*") if d.is_dir()]) == 1


def test_quick_keeps_command_line_values_and_says_what_it_set():
    """quick=true merges quick_profile except where the command line set a value; a quick
    dqn.overrides list goes before the command line's (later overrides win in Hydra)."""
    from hydra import compose, initialize_config_dir

    from uav_torchrl import figures as F

    argv = ["quick=true", "seeds=2", "retrain=true", "env.num_uavs=12", 'dqn.overrides=["optim.lr=0.01"]']
    with initialize_config_dir(config_dir=str(ROOT / "configs" / "recipe"), version_base="1.3"):
        cfg = compose("fig3c_uav_speed", overrides=argv)
    said = []
    out = F.resolve(cfg, overrides=argv, log=said.append)
    assert out.seeds == 2 and out.retrain is True and out.episodes_per_seed == 1  # the profile's, not 2
    assert dict(out.env) == {"num_uavs": 12, "episode_steps": 30}  # the profile's field and the user's
    assert list(out.dqn.overrides)[-1] == "optim.lr=0.01" and len(out.dqn.overrides) > 1
    assert len(said) == 1 and "kept from the command line: seeds=2" in said[0] and "retrain=True" in said[0]


def test_figure_json_paths_are_relative_to_the_repository(tmp_path):
    """Absolute paths (whole strings, and inside the command line) become relative to the repository
    root; other strings (a label with a slash, a URL) stay; each named checkpoint gets its sha256."""
    root = tmp_path / "repo"
    report = {"command": f"recipes/fig.py cache_dir={root}/cache 'checkpoints={{team: [{root}/a.pt,/elsewhere/b.pt]}}' url=https://x.org/y",
              "team_checkpoints": [str(root / "a.pt")], "label": "mean F_m / T", "config": {"cache_dir": str(root / "c"),
              "title": "area /m2 of the hall"}}
    got = F.relative_paths(report, root)
    assert got["command"] == ("recipes/fig.py cache_dir=cache 'checkpoints={team: [a.pt,"
                              + os.path.relpath("/elsewhere/b.pt", root) + "]}' url=https://x.org/y")
    assert got["team_checkpoints"] == ["a.pt"] and got["config"]["cache_dir"] == "c"
    assert got["label"] == "mean F_m / T" and got["config"]["title"] == "area /m2 of the hall"  # not a whole path
    ckpt = tmp_path / "x.pt"
    ckpt.write_bytes(b"abc")
    hashes = F.checkpoint_hashes({"dqn_checkpoints": {"0.001": [str(ckpt)]}, "team_runs": [str(tmp_path / "gone.pt")],
                                  "summary": {"file": str(ckpt)}})
    # sha256("abc"), the FIPS 180-2 test vector
    assert hashes == {F.repo_relative(ckpt): "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad",
                      F.repo_relative(tmp_path / "gone.pt"): None}

"""The value of joint plans (uav_torchrl/search.py: plan_features, PlanValue; its fit in self_improve.py)."""

from __future__ import annotations

import pytest
import torch

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.envs.goals import TeamTracker, goal_grid
from uav_torchrl.models.team import TEAM_DEFAULTS, fresh_team_actor
from uav_torchrl.search import PlanValue, Rollouts, plan_features, roll_out, scores_at_boundary

CONFIG = UAVEnvConfig.paper(num_uavs=16, num_antennas=16, episode_steps=40, speed_kmh=36.0)
SETTINGS = {**TEAM_DEFAULTS, "dim": 16, "conv_channels": 4, "cell_stride": 4, "kept_goals": True, "decision_every": 10}


def test_the_untrained_value_is_the_hand_made_interpolation():
    """rate 0.2 now, 0.6 at the goals, the UAVs half-way in time on average: 0.6 - 0.5 x 0.5 x 0.4."""
    features = torch.tensor([[0.5, 0.2, 0.6, 0.5, 1.0], [0.1, 0.3, 0.3, 0.9, 1.0], [0.9, 0.4, 0.7, 0.0, 0.0]])
    assert torch.allclose(PlanValue()(features), torch.tensor([0.5, 0.3, 0.7]))


def _start(num_envs=1, seed=3, floorplan="paper_hall"):
    config = CONFIG.replace(floorplan=floorplan)
    env = UAVNavigationEnv(config, num_envs=num_envs, seed=seed, rng="scenario")
    env.reset()
    grid = goal_grid(env, 4)
    tracker = TeamTracker(grid, num_envs, config.num_uavs, "cpu", torch.Generator().manual_seed(0))
    return env, grid, tracker


def test_plan_features_by_hand():
    """Open hall, UAVs at zone centres: the path to a goal d zones away is d zone lengths; hovering
    UAVs' coverage at their goals is the next slot's coverage when they hover (a copy of the streams)."""
    env, grid, tracker = _start(floorplan="open")
    c = env.config
    graph = grid.graph
    k = c.num_uavs
    cells = torch.arange(k) * 3 % grid.num_cells
    zone = grid.cell_zone[cells]
    env._state["position_m"] = graph.centres_m[grid.cell_zone[torch.arange(k) * 5 % grid.num_cells]][None].clone()
    tracker.steps = torch.full((1,), 10.0)
    tracker.goal = torch.where(torch.arange(k) < 8, cells, torch.full_like(cells, grid.num_cells))[None]
    start = env._state["covered_count"].clone()
    env._state["covered_count"] = start + torch.linspace(0, 1, c.num_zones)[None] * 4  # 4 slots of the decision

    features = plan_features(env, tracker, graph, start, 4)[0]
    left = c.episode_steps - 10
    here = graph.zone_index(env._state["position_m"])[0]
    row, col = here // c.grid_size, here % c.grid_size
    hops = ((zone // c.grid_size - row).abs() + (zone % c.grid_size - col).abs()).float()
    arrival = torch.where(torch.arange(k) < 8, hops * c.zone_m / c.step_length_m / left, torch.zeros(k)).clamp_max(1.0)
    assert features[0] == pytest.approx(left / c.episode_steps)
    assert features[1] == pytest.approx(float(torch.linspace(0, 1, c.num_zones).mean()))
    assert features[3] == pytest.approx(float(arrival.mean()), abs=1e-6)
    assert features[4] == pytest.approx(float(arrival.max()), abs=1e-6)

    tracker.goal = torch.full((1, k), grid.num_cells)  # all hover: at their goals now
    counter = env._streams.counter.clone()
    hovering = plan_features(env, tracker, graph, start, 4)[0]
    assert torch.equal(env._streams.counter, counter)  # the rollout's own draws untouched
    before = env._state["covered_count"].clone()
    from uav_torchrl.search import lean_step

    lean_step(env, torch.zeros(1, k, dtype=torch.long))
    assert hovering[2] == pytest.approx(float((env._state["covered_count"] - before).mean()))
    assert hovering[3] == 0.0 and hovering[4] == 0.0


def test_samples_leave_a_rollout_unchanged_and_a_cut_rollout_scores_as_its_sample():
    """A rollout to the end gives the same score with or without recording the value's samples; cut
    at decision h with a value, it gives what the full rollout's sample at boundary h gives."""
    actor = fresh_team_actor(SETTINGS, 0, log_prob=False).eval()
    env, grid, tracker = _start(num_envs=2, seed=5)
    goals = torch.randint(0, grid.num_cells + 1, (2, CONFIG.num_uavs), generator=torch.Generator().manual_seed(1))
    td = env.reset()
    rollouts = Rollouts(env.config, grid, env)
    index, keys = torch.tensor([0, 1, 1]), torch.tensor([11, 12, 12])
    value = PlanValue(8)
    torch.nn.init.normal_(value.net[-1].weight, std=0.1)  # a value that is not the interpolation

    def run(**kwargs):
        copy_env, copy_tracker = rollouts.copy_in(tracker, td, index, keys)
        return roll_out(copy_env, copy_tracker, goals[index], actor, 10, continuation="hold", **kwargs)

    plain = run()
    samples = []
    recorded = run(samples=samples)
    assert torch.equal(plain, recorded)
    assert [int(s["boundary"][0]) for s in samples] == [1, 2, 3] and all(s.batch_size == (3,) for s in samples)
    assert torch.allclose(samples[0]["so_far"] + samples[0]["rate"] * samples[0]["features"][:, 0], plain)
    assert torch.allclose(plain[1], plain[2])  # the same scenario, goals and stream
    for h in (1, 2):
        cut = run(horizon=h, value=value)
        assert torch.allclose(cut, scores_at_boundary(samples, h, value, (3,)), atol=1e-6)
    with pytest.raises(ValueError, match="hold"):
        run(samples=[], horizon=2)


def test_horizon_regrets_by_hand():
    """Three candidates whose full rollouts score 0.30, 0.33, 0.31; cut at boundary 1 (half the
    episode left, nothing covered so far), the rate held picks the third, the interpolation the second."""
    from tensordict import TensorDict

    from uav_torchrl.algorithms.self_improve import horizon_regrets

    scores = torch.tensor([[0.30, 0.33, 0.31]])
    features = torch.tensor([[0.5, 0.1, 0.2, 0.0, 0.0], [0.5, 0.2, 0.9, 0.0, 0.0], [0.5, 0.5, 0.1, 0.0, 0.0]])
    sample = TensorDict({"features": features, "rate": torch.zeros(3), "so_far": torch.zeros(3),
                         "boundary": torch.ones(3, dtype=torch.long)}, batch_size=[3])
    regrets = horizon_regrets(scores, [sample], 1, PlanValue())
    assert torch.allclose(regrets, torch.tensor([0.0, 0.0, 0.02, 0.03]))
    assert torch.isnan(horizon_regrets(scores, [sample], 2, PlanValue())[:3]).all()  # no rollout reached it


def test_the_figures_and_render_fly_the_team_navigator_with_search(tmp_path):
    """team.search / team.search_options of a figure recipe reach load_policy: its team policy is
    the SearchPolicy with the checkpoint's plan value at the given horizon."""
    from uav_torchrl.checkpoint import FORMAT, save_checkpoint
    from uav_torchrl.figures.checkpoints import Learned, policy_for
    from uav_torchrl.policies import SearchPolicy

    value = PlanValue(8)
    path = str(tmp_path / "team.pt")
    save_checkpoint({"format": FORMAT, "model": fresh_team_actor(SETTINGS, 0).state_dict(),
                     "model_cfg": {"name": "team", **SETTINGS, "init_seed": 0}, "env_config": {},
                     "plan_value": {"hidden": 8, "state": value.state_dict()}}, path)
    learned = Learned(["team"], CONFIG, None, None, None, None, "", [path], None,
                      {"search": 3, "search_options": {"horizon": 2, "continuation": "greedy"}})
    policy, _ = policy_for("team", CONFIG, {"index": 0, "eval_seeds": [1]}, learned)
    assert isinstance(policy, SearchPolicy) and policy.num_candidates == 3 and policy.horizon == 2
    x = torch.rand(4, 5)
    assert torch.equal(policy.value(x), value(x).detach())

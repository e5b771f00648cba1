"""Per-decision search (uav_torchrl.search) and the fresh-weights option of team checkpoints."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.envs.goals import TeamTracker, goal_grid, goal_moves
from uav_torchrl.envs.streams import ScenarioStreams
from uav_torchrl.policies import GoalPolicy, SearchPolicy
from uav_torchrl.search import Rollouts, check_search, roll_out
from uav_torchrl.checkpoint import FORMAT, save_checkpoint
from uav_torchrl.policies import load_policy
from uav_torchrl.models.team import TEAM_DEFAULTS, fresh_team_actor, make_team_actor

CONFIG = UAVEnvConfig.paper(num_uavs=16, num_antennas=16, episode_steps=40, speed_kmh=36.0)
SETTINGS = {**TEAM_DEFAULTS, "dim": 16, "conv_channels": 4, "cell_stride": 4, "kept_goals": True, "decision_every": 10}


def _actor(seed=0):
    actor = fresh_team_actor(SETTINGS, seed, log_prob=False)
    return actor.eval().requires_grad_(False)


def _episode(policy, env):
    td = env.reset()
    actions = []
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(CONFIG.episode_steps):
            td = policy(td)
            actions.append(td["agents", "action"].clone())
            td = env.step(td)["next"]
    return torch.stack(actions), float(td["coverage_score"].mean())


def test_search_options_fail_in_one_line():
    for bad, match in (((0, 0.1, "greedy", None), "search=0"), ((4, 0.0, "greedy", None), "temperature"),
                       ((4, 0.1, "beam", None), "continuation"), ((4, 0.1, "hold", 0), "horizon")):
        with pytest.raises(ValueError, match=match):
            check_search(*bad)


def test_one_candidate_is_the_network_alone():
    actor = _actor()
    env = UAVNavigationEnv(CONFIG, seed=3)
    alone, _ = _episode(GoalPolicy(actor, env, 10, 4), env)
    env = UAVNavigationEnv(CONFIG, seed=3)
    searched, _ = _episode(SearchPolicy(actor, env, 10, 4, num_candidates=1), env)
    assert torch.equal(alone, searched)


def test_a_searched_episode_repeats_for_its_seed():
    actor = _actor()
    runs = []
    for _ in range(2):
        env = UAVNavigationEnv(CONFIG, seed=4)
        policy = SearchPolicy(actor, env, 10, 4, num_candidates=4, temperature=1.0)
        policy.set_seed(7)
        torch.manual_seed(len(runs))  # torch's global generator must not matter
        runs.append(_episode(policy, env)[0])
    assert torch.equal(runs[0], runs[1])


def test_a_rollout_scores_what_the_env_would_give():
    """Goals held from t = 10 to the end: roll_out's score on the copy = the env's own episode score."""
    actor = _actor()
    env = UAVNavigationEnv(CONFIG, num_envs=2, seed=1, rng="scenario")
    grid = goal_grid(env, 4)
    tracker = TeamTracker(grid, 2, CONFIG.num_uavs, "cpu", torch.Generator().manual_seed(0))
    td = env.reset()
    gen = torch.Generator().manual_seed(0)
    goals = torch.randint(0, grid.num_cells + 1, (2, CONFIG.num_uavs), generator=gen)
    graph = grid.graph.for_plans(None)
    for t in range(CONFIG.episode_steps):
        if t == 10:  # copy the scenarios as the search does, with the env's own streams
            rollouts = Rollouts(CONFIG, grid, env)
            index = torch.tensor([0, 1, 1])
            copy_env, copy_tracker = rollouts.copy_in(tracker, td, index, env._streams.key[index])
            copy_env._streams = env._streams.select(index)
            scores = roll_out(copy_env, copy_tracker, goals[index], actor, 10, continuation="hold")
        out = env.simulate_step(goal_moves(env._state["position_m"], goals, grid, graph))
        tracker.observe(out["agents/position_m"], out["agents/sinr_db"], None)
        td = env._pack(out)
    assert torch.allclose(scores, out["coverage_score"][index, 0], atol=1e-6)


def test_search_never_plays_a_candidate_it_scored_below_another():
    actor = _actor()
    env = UAVNavigationEnv(CONFIG, seed=2)
    policy = SearchPolicy(actor, env, 10, 4, num_candidates=6, temperature=1.0, continuation="hold")
    td = env.reset()
    with torch.no_grad():
        td = policy(td)
    scores, goals = policy.last_scores, policy.last_candidates
    assert scores.shape == (1, 6) and goals.shape == (1, 6, CONFIG.num_uavs)
    assert float(scores.std()) > 0 and torch.isfinite(scores).all() and 0 < float(scores.max()) <= 1
    assert torch.equal(policy.tracker.goal[0], goals[0, int(scores.argmax())])
    # candidate 0 is the network's greedy decoding: the network alone plays it
    alone = GoalPolicy(actor, env, 10, 4)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        alone(env.reset())
    assert torch.equal(alone.tracker.goal[0], goals[0, 0])


def test_fresh_weights_are_the_seeded_initialisation(tmp_path):
    state = torch.random.get_rng_state()
    a, b, c = _actor(3), _actor(3), _actor(4)
    assert torch.equal(torch.random.get_rng_state(), state)  # torch's global generator untouched
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert any(not torch.equal(sa[k], sc[k]) for k in sa)
    torch.manual_seed(3)  # what train_team does: seed torch, then build the actor
    direct = make_team_actor(SETTINGS, log_prob=False).state_dict()
    assert all(torch.equal(sa[k], direct[k]) for k in sa)
    # a checkpoint with other weights: weights="fresh" gives its init_seed's, "trained" its own
    trained = {k: v + 1.0 for k, v in sa.items()}
    path = str(tmp_path / "team.pt")
    save_checkpoint({"format": FORMAT, "model": trained, "model_cfg": {"name": "team", **SETTINGS, "init_seed": 3},
                     "env_config": {}, "cfg": {"seed": 99}}, path)
    env = UAVNavigationEnv(CONFIG, seed=0)
    fresh = load_policy(path, env, weights="fresh").goal_policy.state_dict()
    loaded = load_policy(path, env).goal_policy.state_dict()
    assert all(torch.equal(fresh[k], sa[k]) for k in sa)
    assert all(torch.equal(loaded[k], trained[k]) for k in sa)
    assert isinstance(load_policy(path, env, search=4), SearchPolicy)
    with pytest.raises(ValueError, match="weights="):
        load_policy(path, env, weights="random")


def test_streams_select_copies():
    s = ScenarioStreams(torch.tensor([1, 2, 3]))
    t = s.select(torch.tensor([2, 2]))
    s.uniform((3, 4))
    assert torch.equal(t.counter, torch.zeros(2, dtype=torch.long))


@pytest.mark.parametrize("search", [1, 4])
def test_team_policy_built_for_one_pool_flies_another_pools_plans(search):
    """Generated halls: the pool of plans follows the env's seed. A policy built on the validation
    seeds' pool and evaluated on other seeds (the final evaluation of a run) must fly those seeds'
    walls: legal moves of the right plan never crash, the wrong plan's goals and walls do."""
    from uav_torchrl.evaluation import evaluate_policy

    config = CONFIG.replace(floorplan="generated", plan_pool_size=4, num_uavs=8, episode_steps=30)
    template = UAVNavigationEnv(config, seed=400000)
    policy = SearchPolicy(_actor(), template, 10, 4, num_candidates=search)
    result = evaluate_policy(policy, config, [200000, 200001])
    assert result["mean"]["crash_rate"] == 0.0
    assert policy.pool_seeds == UAVNavigationEnv(config, seed=200000).pool.seeds != template.pool.seeds

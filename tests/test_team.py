"""The team navigator: goal actions, exclusive decoding, the team network, the MAPPO loop."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from uav_torchrl.baselines import make_baseline
from uav_torchrl.baselines.evolutionary import evolve_targets
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.envs.goals import GOAL_KEY, GoalActions, goal_grid, target_zones
from uav_torchrl.policies import GoalPolicy
from uav_torchrl.evaluation import evaluate_policy
from uav_torchrl.models.team import ExclusiveCategorical, TeamActor, disk_overlap
from uav_torchrl.algorithms.imitation import planner_cells
from uav_torchrl.models.team import TEAM_DEFAULTS, make_team_actor

SMALL = dict(num_uavs=8, num_antennas=32, floorplan="open", speed_kmh=36.0, episode_steps=100)


def small(**overrides) -> UAVEnvConfig:
    return UAVEnvConfig.paper(**{**SMALL, **overrides})


def test_target_zones_are_every_strideth_zone_centre():
    zones = target_zones(4, 2)  # rows / cols 1 and 3 of a 4 x 4 grid
    assert zones.tolist() == [5, 7, 13, 15]
    assert target_zones(32, 1).numel() == 1024 and target_zones(32, 2).numel() == 256


def test_disk_overlap_by_hand():
    xy = torch.tensor([[0.0, 0.0], [3.0, 0.0], [6.0, 0.0], [7.0, 0.0]])
    k = disk_overlap(xy, radius=3.0)
    # d = 0: the same disk; d = R: (2 / pi) (acos(1/2) - (1/2) sqrt(3/4)) = 0.3910; d >= 2R: none
    assert k[0, 0] == pytest.approx(1.0)
    assert k[0, 1] == pytest.approx((2 / math.pi) * (math.acos(0.5) - 0.5 * math.sqrt(0.75)), abs=1e-5)
    assert k[0, 2] == pytest.approx(0.0, abs=1e-6) and k[0, 3] == 0.0
    assert torch.allclose(k, k.T)


def test_exclusive_categorical_log_prob_by_hand():
    # two UAVs, two cells + stay; UAV 1 decodes first (lower rank)
    logits = torch.tensor([[[1.0, 2.0, 0.0], [0.5, 0.0, -1.0]]])
    rank = torch.tensor([[0.9, 0.1]])
    overlap = torch.tensor([[1.0, 0.25], [0.25, 1.0]])
    repulsion = torch.tensor([[[2.0], [0.0]]])
    dist = ExclusiveCategorical(logits, rank, repulsion, kernel=lambda: overlap)
    goal = torch.tensor([[1, 0]])  # UAV 1 takes cell 0 first, then UAV 0 takes cell 1
    lp = dist.log_prob(goal)
    first = math.log(math.exp(0.5) / (math.exp(0.5) + math.exp(0.0) + math.exp(-1.0)))
    # UAV 0: cell 0 taken (masked), cell 1's logit 2 - 2 * 0.25 = 1.5, stay 0
    second = math.log(math.exp(1.5) / (math.exp(1.5) + math.exp(0.0)))
    assert lp[0, 1].item() == pytest.approx(first, abs=1e-5)
    assert lp[0, 0].item() == pytest.approx(second, abs=1e-5)


def test_exclusive_categorical_joint_probabilities_sum_to_one():
    torch.manual_seed(0)
    k, n = 3, 4  # 3 cells + stay
    logits = torch.randn(1, k, n)
    rank = torch.rand(1, k)
    overlap = torch.rand(n - 1, n - 1)
    dist = ExclusiveCategorical(logits, rank, torch.rand(1, k, 1), kernel=lambda: overlap)
    goals = torch.cartesian_prod(*[torch.arange(n)] * k)  # every joint goal, [n^k, k]
    taken_twice = [(g[:-0 or None] < n - 1).sum() != len(set(x for x in g.tolist() if x < n - 1)) for g in goals]
    total = 0.0
    for g, bad in zip(goals, taken_twice):
        lp = dist.log_prob(g[None])
        if bad:  # a cell chosen by two UAVs has probability 0
            assert torch.isinf(lp).any()
        else:
            total += lp.sum().exp().item()
    assert total == pytest.approx(1.0, abs=1e-5)


@pytest.mark.parametrize("kept", [False, True])
def test_coverage_gain_log_prob_equals_decoding_one_uav_after_another(kept):
    """The vectorised log-probability with the coverage gain equals the decoder's sequential rule;
    kept: each UAV's gain also counts the current goals of the UAVs decoded after it."""
    torch.manual_seed(0)
    b, k, c, o, m = 2, 4, 5, 3, 7
    logits, rank, arrival = torch.randn(b, k, c + 1), torch.rand(b, k), torch.rand(b, k, c)
    window = torch.randint(-1, m, (b, c, o))
    window[..., 0] = torch.randint(0, m, (b, c))
    weight = torch.rand(b, k, 1) * 5
    current = torch.randint(0, c + 1, (b, k)) if kept else None
    dist = ExclusiveCategorical(logits, rank, None, weight, arrival, window, current_goal=current)
    goal = dist.sample()
    want = torch.zeros(b, k)
    for s in range(b):  # by hand: zones' first coverage so far, gain = mean over a cell's zones of (first - arrival)+
        first, taken = torch.ones(m), set()
        order = rank[s].argsort().tolist()
        for i, u in enumerate(order):
            seen = first.clone()
            for later in order[i + 1:] if kept else []:  # the goals the later UAVs fly until they decide
                cell = int(current[s, later])
                if cell < c:
                    zones = window[s, cell][window[s, cell] >= 0]
                    seen[zones] = torch.minimum(seen[zones], arrival[s, later, cell])
            valid = window[s] >= 0
            gain = ((seen[window[s].clamp_min(0)] - arrival[s, u][:, None]).clamp_min(0) * valid).mean(-1)
            row = torch.cat([logits[s, u, :c] + weight[s, u] * gain, logits[s, u, c:]])
            row[list(taken)] = float("-inf")
            want[s, u] = torch.log_softmax(row, -1)[goal[s, u]]
            cell = int(goal[s, u])
            if cell < c:
                taken.add(cell)
                zones = window[s, cell][window[s, cell] >= 0]
                first[zones] = torch.minimum(first[zones], arrival[s, u, cell])
    assert torch.allclose(dist.log_prob(goal), want, atol=1e-5)


def test_greedy_decoding_takes_each_uavs_most_likely_goal_given_those_before():
    """mode (decoded one UAV at a time, the repulsion summed incrementally) picks for every UAV the
    argmax of its conditional distribution as log_prob computes it (all UAVs at once)."""
    torch.manual_seed(3)
    b, k, c, o, m = 3, 5, 6, 3, 9
    logits, rank, arrival = torch.randn(b, k, c + 1), torch.rand(b, k), torch.rand(b, k, c)
    window = torch.randint(-1, m, (b, c, o))
    window[..., 0] = torch.randint(0, m, (b, c))
    overlap = torch.rand(c, c)
    dist = ExclusiveCategorical(logits, rank, torch.rand(b, k, 1) * 3, torch.rand(b, k, 1) * 5, arrival, window,
                                kernel=lambda: overlap, current_goal=torch.randint(0, c + 1, (b, k)))
    goal = dist.mode
    best = dist.log_prob(goal)
    for u in range(k):  # UAV u's conditional does not depend on its own goal: try every other one
        for v in range(c + 1):
            other = goal.clone()
            other[:, u] = v
            assert (dist.log_prob(other)[:, u] <= best[:, u] + 1e-6).all()


def test_a_uav_leaves_a_cell_to_the_later_uav_that_flies_there_first():
    """Kept goals: UAV 0 (decoded first) would take cell 0, the better one; UAV 1, decoded later, is
    already on its way there and arrives sooner, so with kept goals UAV 0 takes cell 1 instead."""
    logits = torch.full((1, 2, 3), -10.0)
    logits[..., :2] = 0.0
    rank = torch.tensor([[0.1, 0.9]])
    window = torch.tensor([[[0, 1], [2, -1]]])  # cell 0 covers zones 0 and 1, cell 1 zone 2
    arrival = torch.tensor([[[0.5, 0.5], [0.1, 0.9]]])  # UAV 1 reaches cell 0 at 0.1
    weight = torch.full((1, 2, 1), 100.0)
    current = torch.tensor([[2, 0]])  # UAV 0 stays, UAV 1 flies to cell 0
    without = ExclusiveCategorical(logits, rank, None, weight, arrival, window).mode
    kept = ExclusiveCategorical(logits, rank, None, weight, arrival, window, current_goal=current).mode
    assert without.tolist() == [[0, 1]]  # gains 0.5 (cell 0) against 0.25 (cell 1)
    assert kept.tolist() == [[1, 0]]  # cell 0's zones are covered from 0.1 by UAV 1: gain 0 for UAV 0


def test_two_uavs_in_one_spot_get_different_cells():
    torch.manual_seed(1)
    logits = torch.randn(1, 1, 6).expand(1, 2, 6).clone()  # identical inputs -> identical logits
    logits[..., -1] = -10.0  # stay unattractive
    dist = ExclusiveCategorical(logits, torch.tensor([[0.3, 0.7]]))
    goal = dist.mode
    assert goal[0, 0] != goal[0, 1]
    assert goal[0, 0] == logits[0, 0].argmax()  # the first in rank order takes the best cell


def _team_input(k: int, g: int = 8, stride: int = 2, seed: int = 0) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    c = target_zones(g, stride).numel()
    obs = torch.rand(1, k, 12, generator=gen)
    obs[..., 11] = 0.3
    return {"team_map": torch.rand(1, 13, g, g, generator=gen), "team_cells": torch.rand(1, c, 3, generator=gen),
            "team_obs": obs, "travel": torch.rand(1, k, c, generator=gen),
            "goal_mask": torch.ones(1, k, c + 1, dtype=torch.bool),
            "current_goal": torch.randint(0, c + 1, (1, k), generator=gen)}


def test_team_actor_is_permutation_equivariant():
    torch.manual_seed(0)
    net = TeamActor(dim=32, heads=4, conv_channels=8).eval()
    x = _team_input(6)
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    with torch.no_grad():
        out = net(**x)
        px = {**x, "team_obs": x["team_obs"][:, perm], "travel": x["travel"][:, perm], "goal_mask": x["goal_mask"][:, perm],
              "current_goal": x["current_goal"][:, perm]}
        permuted = net(**px)
    for mine, theirs in zip(permuted, out):  # logits, repulsion, gain weight, arrival
        assert torch.allclose(mine, theirs[:, perm], atol=1e-5)


def test_one_actor_runs_at_every_team_size_and_hall():
    actor = make_team_actor({**TEAM_DEFAULTS, "dim": 32, "conv_channels": 8, "cell_stride": 2})
    for k, plan in ((8, "open"), (32, "paper_hall"), (48, "maze")):
        config = UAVEnvConfig.paper(num_uavs=k, floorplan=plan)
        env = UAVNavigationEnv(config, seed=0)
        policy = GoalPolicy(actor, env, decision_every=10, cell_stride=2)
        td = env.reset()
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = policy(td)
        action = td["agents", "action"]
        assert action.shape == (1, k)
        goals = policy.tracker.goal[0]
        cells = goals[goals < policy.grid.num_cells]
        assert cells.unique().numel() == cells.numel()  # no cell given to two UAVs


def test_goal_actions_rewards_add_up_to_the_coverage_score_and_never_crash():
    config = UAVEnvConfig.paper(num_uavs=6, num_antennas=32, floorplan="generated", plan_pool_size=3,
                                episode_steps=40, speed_kmh=36.0)
    base = UAVNavigationEnv(config, num_envs=3, seed=3)
    env = TransformedEnv(base, GoalActions(base, decision_every=8, cell_stride=2, link_draws=1))
    td = env.reset()
    team, mine, crashes = torch.zeros(3), torch.zeros(3), 0.0
    gen = torch.Generator().manual_seed(0)
    for _ in range(5):
        mask = td["agents", "goal_mask"]
        td[GOAL_KEY] = torch.rand(mask.shape, generator=gen).masked_fill(~mask, -1.0).argmax(-1)
        nxt = env.step(td)["next"]
        team += nxt["reward"][:, 0]
        mine += nxt["agents", "reward"][..., 0].sum(-1)
        crashes += nxt["agents", "crashed"].float().sum().item()
        td = nxt
    assert td["done"].all()
    # score = mean over slots of the covered fraction = sum of decision rewards x 8 / 40
    assert torch.allclose(team * 8 / 40, td["coverage_score"][:, 0], atol=1e-5)
    assert (mine <= team + 1e-6).all()  # zones covered by one UAV alone are a subset of the covered zones
    assert crashes == 0.0


def test_the_gas_targets_as_goals_reproduce_the_ga():
    """On the zone grid itself (cell_stride=1) the GA's targets, given as goals once, fly the GA's flight."""
    config = small(floorplan="paper_hall", num_uavs=6)
    ga = make_baseline("evolutionary", UAVNavigationEnv(config, seed=0), population=16, generations=10)

    class GATargets(torch.nn.Module):  # the planner's own targets, as goals
        def __init__(self, env):
            super().__init__()
            self.gen, self.env = torch.Generator(), env

        def set_seed(self, seed):
            self.gen.manual_seed(int(seed))

        def forward(self, td):
            start = td["agents", "position_m"]
            graph = goal_grid(self.env, 1, link_draws=1).graph
            genes, _ = evolve_targets(start, graph, config, self.gen, population=16, generations=10)
            return td.set(GOAL_KEY, graph.zone_index(genes))

    oracle = GATargets(UAVNavigationEnv(config, seed=0))
    goals = GoalPolicy(oracle, UAVNavigationEnv(config, seed=0), decision_every=config.episode_steps, cell_stride=1)
    goals.set_seed = oracle.set_seed
    seeds = [5, 6]
    want = evaluate_policy(ga, config, seeds)["per_seed"]["coverage_score"]
    got = evaluate_policy(goals, config, seeds)["per_seed"]["coverage_score"]
    assert got == pytest.approx(want, abs=1e-6)


def test_planner_cells_are_distinct_and_nearest():
    env = UAVNavigationEnv(small(), seed=0)
    grid = goal_grid(env, 2, link_draws=1)
    g = env.config.grid_size
    # zone (row 1, col 1) is a cell itself; zone (0, 0) snaps to it too but it is taken -> the next nearest
    zone = torch.tensor([[1 * g + 1, 0]])
    cells = planner_cells(zone, grid)
    assert grid.cell_zone[cells[0, 0]] == 1 * g + 1
    assert cells[0, 0] != cells[0, 1]
    assert grid.cell_zone[cells[0, 1]] in (1 * g + 3, 3 * g + 1)  # two hops away, the nearest free cells


@pytest.mark.parametrize("planner", ["greedy", "milp"])
def test_mappo_smoke_trains_evaluates_and_loads(tmp_path, tiny_team_config, planner):
    """Smoke test: the shipped command with loss=mappo (and a warm start) runs end to end; load_policy
    flies the checkpoint."""
    from uav_torchrl.policies import load_policy
    from uav_torchrl.training import train

    cfg = tiny_team_config("warm_start.decisions=4", "warm_start.epochs=1", "loss.minibatch_size=4",
                           f"warm_start.planner={planner}", "warm_start.milp_time_limit_s=1.0")
    metrics = train(cfg, str(tmp_path), progress=False)
    assert metrics["frames"] == 80 and metrics["crash_rate"] == 0.0
    policy = load_policy(str(tmp_path / "checkpoint.pt"), UAVNavigationEnv(small(num_uavs=3)))
    td = policy(UAVNavigationEnv(small(num_uavs=3), seed=0).reset())
    assert td["agents", "action"].shape == (1, 3)


def test_mappo_starts_from_another_runs_network(tmp_path, tiny_team_config):
    """warm_start.from_checkpoint: MAPPO's network before its first batch is that checkpoint's (e.g. a
    self-improvement run's); a network of other settings is refused in one line."""
    from uav_torchrl.algorithms.mappo import MAPPO
    from uav_torchrl.checkpoint import FORMAT, save_checkpoint

    cfg = tiny_team_config()
    learner = MAPPO(cfg, str(tmp_path / "a"))
    theirs = {k: v + 0.5 for k, v in learner.actor.state_dict().items()}
    path = str(tmp_path / "theirs.pt")
    save_checkpoint({"format": FORMAT, "model": theirs, "model_cfg": learner.model_record, "env_config": {}}, path)
    learner = MAPPO(tiny_team_config(f"warm_start.from_checkpoint={path}"), str(tmp_path / "b"))
    assert not torch.equal(learner.actor.state_dict()[next(iter(theirs))], next(iter(theirs.values())))
    log = learner.begin(False)
    assert log == {"warm_start": {"from_checkpoint": path}}
    assert all(torch.equal(learner.actor.state_dict()[k], v) for k, v in theirs.items())
    learner.close()
    learner = MAPPO(tiny_team_config(f"warm_start.from_checkpoint={path}", "model.gain_init=5.0"), str(tmp_path / "c"))
    with pytest.raises(ValueError, match="gain_init"):
        learner.begin(False)
    learner.close()

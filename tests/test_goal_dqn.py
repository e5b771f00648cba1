"""DQN over goal actions (loss=goal_dqn): the TD target by hand, exclusive decoding, compact replay, the command."""

from __future__ import annotations


import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModuleBase
from torch import nn

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.envs.goals import TEAM_KEYS
from uav_torchrl.models.team import ExclusiveCategorical
from uav_torchrl.algorithms.goal_dqn import CompactTeam, GoalQValue, epsilon_at, make_goal_dqn_loss

SMALL = dict(num_uavs=8, num_antennas=32, floorplan="open", speed_kmh=36.0, episode_steps=100)


class LogitsActor(TensorDictModuleBase):
    """A stand-in for the team actor: the decoding over given logits, times one weight (the parameter)."""

    in_keys = [("agents", "goal_logits"), ("agents", "rank")]
    out_keys = []

    def __init__(self) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(()))

    def get_dist(self, td):
        return ExclusiveCategorical(self.weight * td.get(("agents", "goal_logits")), td.get(("agents", "rank")))


def test_td_target_of_a_hand_made_decision_transition():
    """Two UAVs (rank: UAV 0 first), 3 cells + stay, q_scale 0.5, gamma 0.9; transition 0 goes on,
    transition 1 ends the episode. Q of a stored goal is given the goals before it (UAV 1's cell 1
    is taken by UAV 0); the target's max is the greedy decoding's, so UAV 1 cannot take UAV 0's cell."""
    loss = make_goal_dqn_loss(GoalQValue(LogitsActor(), q_scale=0.5), gamma=0.9, loss_function="l2")
    rank = torch.tensor([[0.2, 0.7]]).expand(2, 2)
    now = torch.tensor([[1.0, 5.0, 2.0, 0.0], [1.0, 5.0, 3.0, 0.0]])  # UAV 0, UAV 1
    nxt = torch.tensor([[4.0, 1.0, 0.0, 0.0], [6.0, 2.0, 1.0, 0.0]])
    done = torch.tensor([False, True]).reshape(2, 1, 1).expand(2, 2, 1)
    td = TensorDict({
        "agents": {"goal_logits": now.expand(2, 2, 4), "rank": rank, "goal": torch.tensor([[1, 2], [1, 2]])},
        "next": {"agents": {"goal_logits": nxt.expand(2, 2, 4), "rank": rank,
                            "reward": torch.tensor([0.1, 0.3]).reshape(1, 2, 1).expand(2, 2, 1),
                            "done": done, "terminated": done}},
    }, batch_size=[2])
    out = loss(td)
    predicted = torch.tensor([0.5 * 5.0, 0.5 * 3.0])  # UAV 1: cell 2's logit (cell 1 taken)
    # next state, greedy: UAV 0 takes cell 0 (Q 2.0); UAV 1 then cell 1 (Q 1.0, not cell 0's 3.0)
    target = torch.tensor([[0.1 + 0.9 * 2.0, 0.3 + 0.9 * 1.0], [0.1, 0.3]])
    want = (predicted - target) ** 2
    assert torch.allclose(td["td_error"].reshape(2, 2), want, atol=1e-6)
    assert out["loss"].item() == pytest.approx(want.mean().item(), abs=1e-6)


def test_epsilon_greedy_decoding_never_gives_two_uavs_one_cell_and_keeps_to_legal_cells():
    torch.manual_seed(0)
    logits = torch.randn(200, 6, 5)  # 6 UAVs, 4 cells + stay
    logits[..., 1] = float("-inf")  # cell 1 never allowed
    dist = ExclusiveCategorical(logits, torch.rand(200, 6))
    for eps in (0.0, 0.5, 1.0):
        goal = dist.epsilon_greedy(eps)
        assert not (goal == 1).any()
        for row in goal:
            cells = row[row < 4]
            assert cells.unique().numel() == cells.numel()
    goal, logit = dist.greedy_with_logits()
    assert torch.equal(goal, dist.mode)
    # the sequential decoding's logit of each goal is the vectorised one given the goals before it
    assert torch.allclose(logit, dist.conditional_logits(goal).gather(-1, goal[..., None]).squeeze(-1))


def test_epsilon_one_draws_uniformly_among_the_free_allowed_cells():
    torch.manual_seed(0)
    logits = torch.tensor([[[9.0, float("-inf"), 0.0, float("-inf"), 1.0]]]).expand(6000, 1, 5)
    goal = ExclusiveCategorical(logits, torch.zeros(6000, 1)).epsilon_greedy(1.0)[:, 0]
    share = torch.bincount(goal, minlength=5).float() / 6000
    assert torch.allclose(share, torch.tensor([1 / 3, 0, 1 / 3, 0, 1 / 3]), atol=0.03)


def test_epsilon_schedule_by_hand():
    assert epsilon_at(0, 1000, 0.3, 0.05, 0.5) == pytest.approx(0.3)
    assert epsilon_at(250, 1000, 0.3, 0.05, 0.5) == pytest.approx(0.175)
    assert epsilon_at(900, 1000, 0.3, 0.05, 0.5) == pytest.approx(0.05)


def test_compact_replay_rebuilds_the_team_observation():
    """What the buffer keeps of a decision transition rebuilds the env's own team observation."""
    from uav_torchrl.algorithms.parts import make_env

    config = UAVEnvConfig.paper(**{**SMALL, "floorplan": "generated", "plan_pool_size": 2, "episode_steps": 30})
    env = make_env(config, 2, seed=0, goals=(10, 2))  # decisions of 10 slots, every 2nd zone a target cell
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    mask = td["agents", "goal_mask"]
    td["agents", "goal"] = torch.rand(mask.shape, generator=gen).masked_fill(~mask, -1.0).argmax(-1)
    td = env.step(td)
    compact = CompactTeam(env.transform.grid)
    stored = compact.inv(td.clone())
    assert sum(v.nbytes for v in stored.values(True, True)) < 0.05 * sum(v.nbytes for v in td.values(True, True))
    rebuilt = compact(stored)
    for key in [*TEAM_KEYS, *(("next", *((k,) if isinstance(k, str) else k)) for k in TEAM_KEYS)]:
        assert torch.allclose(rebuilt[key].float(), td[key].float(), atol=1e-6), key


def test_goal_dqn_smoke_trains_evaluates_and_loads_at_another_team_size(tmp_path, tiny_team_config):
    """Smoke test: the shipped command with model=team loss=goal_dqn runs end to end, and load_policy
    flies its checkpoint on the plain env with another K, no cell given to two UAVs."""
    from uav_torchrl.policies import load_policy
    from uav_torchrl.training import train

    cfg = tiny_team_config("loss=goal_dqn", "loss.batch_size=4", "loss.updates_per_batch=2")
    metrics = train(cfg, str(tmp_path), progress=False)
    assert metrics["frames"] == 80 and metrics["updates"] == 4 and metrics["crash_rate"] == 0.0
    env = UAVNavigationEnv(UAVEnvConfig.paper(**{**SMALL, "num_uavs": 5}), seed=0)
    policy = load_policy(str(tmp_path / "checkpoint.pt"), env)
    td = policy(env.reset())
    assert td["agents", "action"].shape == (1, 5)
    goals = policy.tracker.goal[0]
    cells = goals[goals < policy.grid.num_cells]
    assert cells.unique().numel() == cells.numel()

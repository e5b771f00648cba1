"""DQN over goal actions (``loss=goal_dqn``): the team navigator's goals, network and decoding, learnt
by DQN instead of MAPPO (the comparison row of docs/team.md).

    Q-values: each UAV's Q over its goals [.., K, C + 1] is ``loss.q_scale`` x the decoding's own
    logits given the goals of the UAVs decoded before it (``ExclusiveCategorical.conditional_logits``:
    pointer, flight time, coverage gain, repulsion; the taken cells -inf). Greedy in Q is therefore
    the MAPPO policy's greedy decoding, and the untrained network is the decoder with fresh weights.
    collect   -> a Collector over the decision env (GoalActions); the policy decodes greedily, each UAV
                 in turn taking with probability epsilon a uniform draw among its free legal cells
    store     -> decision-level transitions in a TensorDictReplayBuffer, compact (``CompactTeam``:
                 positions, links, coverage counts; the team observation is rebuilt on sample)
    update    -> loss.updates_per_batch steps of TorchRL's DQNLoss: per-UAV TD(0) target
                 r_i + gamma Q'_i(s', a'_i | a'_<i), a' the target network's greedy decoding of s'
                 (per decision: the reward of the decision's slots, the discount per decision);
                 SoftUpdate of the target network
    the rest  -> training/runner.py: validation with keep-best, checkpoints, the final evaluation.
A checkpoint holds the team actor's weights under "model", as MAPPO's does: ``load_policy`` returns
the same greedy GoalPolicy (any K, any hall).
"""

from __future__ import annotations

import types
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl._utils import timeit
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Transform
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import DQNLoss, LossModule, SoftUpdate, ValueEstimators

from uav_torchrl.algorithms.base import check_section, config_schema, non_negative, positive_int
from uav_torchrl.algorithms.replay import replay_transforms
from uav_torchrl.algorithms.team import TeamLearner, assign_credit, make_team_optimizer
from uav_torchrl.envs.goals import GOAL_KEY, POSITION_KEY, GoalGrid, team_observation
from uav_torchrl.models.team import make_team_actor

ACTION_VALUE_KEY = ("agents", "action_value")
CHOSEN_VALUE_KEY = ("agents", "chosen_action_value")


class GoalQValue(TensorDictModuleBase):
    """Each UAV's Q-values ("agents", "action_value") [.., K, C + 1] and that of its goal
    ("agents", "chosen_action_value") [.., K, 1]: q_scale x the team actor's decoding logits given
    the goals of the UAVs decoded before it. With ("agents", "goal") in the input (a stored
    transition) those goals are the stored ones; without it (the TD target's next state) the greedy
    decoding's, which it writes as ("agents", "goal"), with only their Q-values."""

    def __init__(self, actor: ProbabilisticActor, q_scale: float) -> None:
        super().__init__()
        self.actor, self.q_scale = actor, float(q_scale)
        self.in_keys = list(actor.in_keys)
        self.out_keys = [ACTION_VALUE_KEY, CHOSEN_VALUE_KEY, GOAL_KEY]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        dist = self.actor.get_dist(td)
        goal = td.get(GOAL_KEY, None)
        if goal is None:  # the greedy decoding's Q-values of its goals only: the TD target's max
            goal, logit = dist.greedy_with_logits()
            td.set(GOAL_KEY, goal)
            return td.set(CHOSEN_VALUE_KEY, self.q_scale * logit[..., None])
        q = self.q_scale * dist.conditional_logits(goal)
        td.set(ACTION_VALUE_KEY, q)
        return td.set(CHOSEN_VALUE_KEY, q.gather(-1, goal.long()[..., None]))


class EpsilonGreedyGoals(TensorDictModuleBase):
    """The collector's policy: the greedy decoding, each UAV in rank order taking with probability
    ``epsilon`` a uniform draw among its legal cells not taken before it (``epsilon_greedy``)."""

    def __init__(self, actor: ProbabilisticActor, epsilon: float) -> None:
        super().__init__()
        self.actor, self.epsilon = actor, float(epsilon)
        self.in_keys, self.out_keys = list(actor.in_keys), [GOAL_KEY]

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        return td.set(GOAL_KEY, self.actor.get_dist(td).epsilon_greedy(self.epsilon))


def epsilon_at(frames: int, total_frames: int, eps_init: float, eps_end: float, fraction: float) -> float:
    """Linear from eps_init at frame 0 to eps_end at ``fraction`` x total_frames, then eps_end."""
    span = max(fraction * total_frames, 1e-9)
    return float(eps_init + (eps_end - eps_init) * min(1.0, frames / span))


# ------------------------------------------------------------------ compact decision transitions
STATE_KEYS = [POSITION_KEY, ("agents", "sinr_db"), ("agents", "distance_m"), ("agents", "rank"),
              ("agents", "current_goal"), "plan_index", "steps", "covered_count", "covered_now"]
NEXT_ONLY = [("agents", "reward"), ("agents", "done"), ("agents", "terminated")]


def _nested(prefix: tuple, key) -> tuple:
    return (*prefix, *((key,) if isinstance(key, str) else key))


class CompactTeam(Transform):
    """Replay-buffer transform of decision transitions [N]: ``inv`` (on extend) keeps the goal, the
    per-UAV rewards and done flags, and of each team observation (root and "next") only the
    scenario's state (STATE_KEYS: positions, links, distances, ranks, current goals, plan, the slots
    so far and each zone's coverage count F_m and whether it is covered now, read off the team
    observation); ``forward`` (on sample) rebuilds the team observation from it
    (``goals.team_observation``): about 5 bytes per zone instead of about 1 MB per observation."""

    def __init__(self, grid: GoalGrid) -> None:
        super().__init__(in_keys=[], out_keys=[])
        self.grid = grid

    def _inv_call(self, td: TensorDictBase) -> TensorDictBase:
        steps, n = float(self.grid.config.episode_steps), td.shape[0]
        for prefix in ((), ("next",)):
            team_map = td.get(_nested(prefix, "team_map"))  # channel 5: F_m / T, 6: covered in the last slot
            td.set(_nested(prefix, "covered_count"), torch.round(team_map[:, 5].reshape(n, -1) * steps))
            td.set(_nested(prefix, "covered_now"), team_map[:, 6].reshape(n, -1) > 0.5)
            td.set(_nested(prefix, "steps"), torch.round(td.get(_nested(prefix, ("agents", "team_obs")))[:, 0, 4] * steps))
        keys = [GOAL_KEY, *STATE_KEYS, *(_nested(("next",), k) for k in STATE_KEYS + NEXT_ONLY)]
        return td.select(*keys, strict=False)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        for prefix in ((), ("next",)):
            sub = td.get(prefix) if prefix else td
            tracker = types.SimpleNamespace(grid=self.grid, covered_count=sub.get("covered_count"),
                                            covered_now=sub.get("covered_now").float(), steps=sub.get("steps"),
                                            goal=sub.get(("agents", "current_goal")))
            obs = team_observation(tracker, sub.get(POSITION_KEY), sub.get(("agents", "sinr_db")),
                                   sub.get(("agents", "distance_m")), sub.get("plan_index", None), sub.get(("agents", "rank")))
            for name, value in obs.items():
                sub.set(tuple(name.split("/")) if "/" in name else name, value)
        return td


# ------------------------------------------------------------------ the learner
def make_goal_dqn_loss(qvalue, *, gamma: float, loss_function: str = "l2", **_: Any) -> LossModule:
    """DQNLoss on each UAV's Q-value of its goal (GoalQValue), a target network, TD(0) per UAV:
    ("agents", "reward") [B, K, 1] with ("agents", "done" / "terminated") of the same shape; gamma per decision."""
    loss = DQNLoss(qvalue, loss_function=loss_function, delay_value=True, action_space="categorical")
    agent = lambda name: ("agents", name)  # noqa: E731
    loss.set_keys(action=agent("goal"), action_value=agent("action_value"), value=agent("chosen_action_value"),
                  reward=agent("reward"), done=agent("done"), terminated=agent("terminated"))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=float(gamma))
    return loss


class GoalDQN(TeamLearner):
    """DQN over goal actions (module docstring)."""

    @staticmethod
    def validate(cfg: DictConfig) -> None:
        TeamLearner.validate(cfg)
        check_section(cfg, "loss", config_schema("loss/goal_dqn.yaml"))
        for key in ("batch_size", "buffer_size", "updates_per_batch"):
            positive_int(f"loss.{key}", cfg.loss[key])
        for key in ("gamma", "tau", "q_scale", "eps_init", "eps_end", "annealing_fraction"):
            non_negative(f"loss.{key}", cfg.loss[key])
        for key in ("eps_init", "eps_end", "tau"):
            if cfg.loss[key] > 1:
                raise ValueError(f"loss.{key}={cfg.loss[key]!r}: must be in [0, 1]")

    def __init__(self, cfg: DictConfig, run_dir: str) -> None:
        self.setup(cfg, run_dir)
        device, lc = cfg.device, cfg.loss
        self.actor = make_team_actor(self.settings, log_prob=False).to(device)
        self.explorer = EpsilonGreedyGoals(self.actor, float(lc.eps_init))
        self.make_collector(self.explorer)
        self.rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(int(lc.buffer_size), device=device), batch_size=int(lc.batch_size),
            transform=replay_transforms(1, float(lc.gamma), CompactTeam(self.env.transform.grid)),
            generator=torch.Generator().manual_seed(int(cfg.seed)))
        self.loss = make_goal_dqn_loss(GoalQValue(self.actor, float(lc.q_scale)), **lc)
        self.target_updater = SoftUpdate(self.loss, tau=float(lc.tau))
        self.optimizer = make_team_optimizer(cfg, self.actor.parameters())
        self.title = f"team navigator (DQN, goal actions), K={self.env_config.num_uavs}"

    def learn(self, data, counters) -> dict[str, float]:
        """Store the batch's decisions, then loss.updates_per_batch DQN steps; anneal epsilon."""
        c = self.cfg.loss
        assign_credit(data, self.credit)
        with timeit("buffer_extend"):
            self.rb.extend(data)
        losses, grad = [], float("nan")
        for _ in range(int(c.updates_per_batch)):
            with timeit("sample"):
                sample = self.rb.sample()
            with timeit("update"):
                loss = self.loss(sample)["loss"]
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                grad = float(torch.nn.utils.clip_grad_norm_(self.loss.parameters(), float(self.cfg.optim.max_grad_norm)))
                self.optimizer.step()
                self.target_updater.step()
            losses.append(float(loss.detach()))
            counters.updates += 1
        terms = {"loss": sum(losses) / len(losses), "grad_norm": grad, "epsilon": self.explorer.epsilon}
        self.explorer.epsilon = epsilon_at(counters.frames, self.total_frames, c.eps_init, c.eps_end, c.annealing_fraction)
        return self.batch_metrics(data, terms, counters)

    def state(self) -> dict[str, Any]:
        """The weights, the loss (target network), the optimizer, the env's state and the replay buffer."""
        return {"model": self.actor.state_dict(), "loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict(),
                "replay": self.rb.state_dict(), "replay_rng": self.rb._rng.get_state(), **self.env_state()}

    def restore(self, ckpt: dict[str, Any]) -> None:
        self.actor.load_state_dict(ckpt["model"])
        self.loss.load_state_dict(ckpt["loss"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.rb.load_state_dict(ckpt["replay"])
        self.rb._rng.set_state(ckpt["replay_rng"])
        self.restore_env_state(ckpt)
        c = self.cfg.loss
        self.explorer.epsilon = epsilon_at(ckpt["frames"], self.total_frames, c.eps_init, c.eps_end, c.annealing_fraction)

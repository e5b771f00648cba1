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
    the rest  -> ppo.train_team: validation with keep-best, checkpoints, the final evaluation.
A checkpoint holds the team actor's weights under "model", as MAPPO's does: ``load_policy`` returns
the same greedy GoalPolicy (any K, any hall).
"""

from __future__ import annotations

import types
from dataclasses import dataclass
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl._utils import timeit
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Transform, TransformedEnv
from torchrl.modules import ProbabilisticActor
from torchrl.objectives import DQNLoss, SoftUpdate

from uav_torchrl.envs.goals import GOAL_KEY, POSITION_KEY, GoalGrid, GoalPolicy, team_observation
from uav_torchrl.objectives import get_loss_entry
from uav_torchrl.training.phases import RunCounters, positive_int
from uav_torchrl.training.ppo import (
    assign_credit, make_team_actor, non_negative, team_collector, team_policy, team_setup, train_team, validate_team,
)
from uav_torchrl.training.replay import replay_transforms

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


# ------------------------------------------------------------------ set-up
def validate_goal_dqn(cfg: DictConfig) -> None:
    """ppo.validate_team, then the DQN's own loss settings (one-line ValueErrors naming the key)."""
    validate_team(cfg)
    for key in ("batch_size", "buffer_size", "updates_per_batch"):
        positive_int(f"loss.{key}", cfg.loss[key])
    non_negative(cfg, "gamma", "tau", "q_scale", "eps_init", "eps_end", "annealing_fraction")
    for key in ("eps_init", "eps_end", "tau"):
        if cfg.loss[key] > 1:
            raise ValueError(f"loss.{key}={cfg.loss[key]!r}: must be in [0, 1]")


@dataclass
class GoalDQNParts:
    """Everything build_goal_dqn makes (TorchRL parts); the fields and methods ppo.train_team uses
    (see ppo.PPOParts), plus the DQN's own."""

    env_config: Any
    eval_config: Any
    settings: dict
    env: TransformedEnv
    actor: ProbabilisticActor
    explorer: EpsilonGreedyGoals
    collector: Collector
    rb: TensorDictReplayBuffer
    loss: DQNLoss
    target_updater: SoftUpdate
    optimizer: torch.optim.Optimizer
    policy: GoalPolicy
    model_record: dict
    plans: dict
    total_frames: int

    def learn(self, data, cfg: DictConfig, counters: RunCounters) -> dict:
        """Store the batch's decisions, then loss.updates_per_batch DQN steps; anneal epsilon."""
        c = cfg.loss
        assign_credit(data, cfg.model.get("credit", "marginal"))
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
                grad = float(torch.nn.utils.clip_grad_norm_(self.loss.parameters(), float(cfg.optim.max_grad_norm)))
                self.optimizer.step()
                self.target_updater.step()
            losses.append(float(loss.detach()))
            counters.updates += 1
        terms = {"loss": sum(losses) / len(losses), "grad_norm": grad, "epsilon": self.explorer.epsilon}
        self.explorer.epsilon = epsilon_at(counters.frames, self.total_frames, c.eps_init, c.eps_end, c.annealing_fraction)
        return terms

    def state(self) -> dict:
        """What checkpoint.pt holds beyond the run record and counters (the replay buffer is not
        saved: a resumed run refills it)."""
        return {"model": self.actor.state_dict(), "loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict()}

    def restore(self, resume: dict) -> None:
        self.actor.load_state_dict(resume["model"])
        self.loss.load_state_dict(resume["loss"])
        self.optimizer.load_state_dict(resume["optimizer"])
        torch.set_rng_state(resume["rng"]["torch"])
        c = resume["cfg"]["loss"]
        self.explorer.epsilon = epsilon_at(resume["frames"], self.total_frames, c["eps_init"], c["eps_end"],
                                           c["annealing_fraction"])


def build_goal_dqn(cfg: DictConfig, run_dir: str) -> GoalDQNParts:
    """The decision env, the team actor as a Q-network, the explorer, collector, buffer, DQNLoss, target updater."""
    t, device, lc = team_setup(cfg), cfg.device, cfg.loss
    env_config, eval_config, settings, plans, env = t.env_config, t.eval_config, t.settings, t.plans, t.env
    actor = make_team_actor(settings, log_prob=False).to(device)
    explorer = EpsilonGreedyGoals(actor, float(lc.eps_init))
    collector = team_collector(t, explorer, cfg)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(int(lc.buffer_size), device=device), batch_size=int(lc.batch_size),
                                transform=replay_transforms(1, float(lc.gamma), CompactTeam(env.transform.grid)),
                                generator=torch.Generator().manual_seed(int(cfg.seed)))
    loss = get_loss_entry(lc.name).build(GoalQValue(actor, float(lc.q_scale)), **lc)
    optimizer = torch.optim.Adam(actor.parameters(), lr=float(cfg.optim.lr))
    return GoalDQNParts(env_config, eval_config, settings, env, actor, explorer, collector, rb, loss,
                        SoftUpdate(loss, tau=float(lc.tau)), optimizer,
                        team_policy(actor, eval_config, settings, device, seed=int(cfg.eval.seed_offset)),
                        {"name": "team", **settings}, plans, collector.total_frames * settings["decision_every"])


def train_goal_dqn(cfg: DictConfig, run_dir: str, *, stop_after_batches: int | None = None, progress: bool = True) -> dict:
    """DQN over goal actions (module docstring), in the team navigator's loop."""
    return train_team(cfg, run_dir, validate_goal_dqn, build_goal_dqn, "DQN", stop_after_batches=stop_after_batches,
                      progress=progress)

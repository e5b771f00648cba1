"""Learning from a planner's flights (DQfD, Hester et al. 2018), as one option of the DQN loop.

``demo.policy=evolutionary`` makes the first ``demo.scenario_share`` of the training scenarios fly
that baseline (the breeder GA plans each episode's end positions from its take-off, then flies
shortest wall-free paths there) instead of the epsilon-greedy navigator. Their frames enter the
same replay buffer, flagged ``"demo"`` [N] bool, so the TD loss learns from them as from any
frame, and every update adds the large-margin term of DQfD on the flagged frames:

    J_E = mean over UAVs of flagged frames of  max_a [Q(s, a) + margin * 1(a != a_E)] - Q(s, a_E),

the max over the legal moves; it is zero once the planner's move a_E beats every other legal move
by ``margin``. ``demo.weight`` scales it against the TD loss.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

ACTION_KEY = ("agents", "action")
VALUE_KEY = ("agents", "action_value")
MASK_KEY = ("agents", "action_mask")
DEMO_KEY = "demo"


def large_margin_loss(action_value: torch.Tensor, expert_action: torch.Tensor, margin: float,
                      action_mask: torch.Tensor | None = None) -> torch.Tensor:
    """DQfD's supervised term, averaged: Q [N, K, A], expert actions [N, K] long, legal moves [N, K, A] bool -> [].

    Illegal moves (mask False) never enter the max; the expert's move is assumed legal.
    """
    bonus = torch.full_like(action_value, float(margin))
    bonus.scatter_(-1, expert_action[..., None], 0.0)
    scored = action_value + bonus
    if action_mask is not None:
        scored = scored.masked_fill(~action_mask, float("-inf"))
    expert_q = action_value.gather(-1, expert_action[..., None])[..., 0]
    return (scored.amax(-1) - expert_q).mean()


def demo_margin_term(actor, sample: TensorDictBase, margin: float) -> torch.Tensor:
    """``large_margin_loss`` on the flagged frames of a replay sample (0 when none is flagged).

    actor: the Q-value actor (writes ("agents", "action_value") [n, K, A]); the
    sample's ("agents", "action") of a flagged frame is the planner's move.
    """
    flagged = sample.get(DEMO_KEY).reshape(-1)
    if not bool(flagged.any()):
        return torch.zeros((), device=flagged.device)
    demo = sample[flagged]
    values = actor(demo.select(*actor.in_keys).clone()).get(VALUE_KEY)  # masked actors: illegal moves at -max
    mask = demo.get(MASK_KEY) if MASK_KEY in demo.keys(True) else None
    return large_margin_loss(values, demo.get(ACTION_KEY).long(), margin, mask)


class DemoMixPolicy(TensorDictModuleBase):
    """The collector's policy with the first ``num_demo`` scenarios flown by ``planner``.

    Runs ``policy`` on every scenario, then overwrites the actions of scenarios [0, num_demo) with
    the planner's (a baseline of ``uav_torchrl.baselines``, which keeps its per-episode plan for
    exactly those scenarios) and writes ``"demo"`` [B] bool (True for them).
    """

    def __init__(self, policy, planner, num_demo: int) -> None:
        super().__init__()
        self.policy, self.planner, self.num_demo = policy, planner, int(num_demo)
        self.in_keys = list(dict.fromkeys([*policy.in_keys, *planner.in_keys, ("agents", "distance_m"),
                                           "coverage_score"]))
        self.out_keys = [*policy.out_keys, DEMO_KEY]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td = self.policy(td)
        flag = torch.zeros(td.batch_size, dtype=torch.bool, device=td.device)
        if self.num_demo:
            rows = td[: self.num_demo]
            planned = self.planner(rows.clone(False)).get(ACTION_KEY)
            action = td.get(ACTION_KEY).clone()
            action[: self.num_demo] = planned.to(action.dtype)
            td.set(ACTION_KEY, action)
            flag[: self.num_demo] = True
        td.set(DEMO_KEY, flag)
        return td

    def planner_state(self) -> dict:
        """The planner's per-episode plan and RNG (checkpointed, so a resumed run flies on exactly)."""
        targets = getattr(self.planner, "targets", None)
        generator = getattr(self.planner, "generator", None)
        return {"targets": None if targets is None else targets.clone(),
                "generator": None if generator is None else generator.get_state()}

    def load_planner_state(self, state: dict) -> None:
        if state.get("targets") is not None:
            self.planner.targets = state["targets"].clone()
        if state.get("generator") is not None:
            self.planner.generator.set_state(state["generator"])

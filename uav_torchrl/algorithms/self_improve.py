"""Self-improvement (``model=team loss=self_improve``): the team navigator taught by its own search.

Rounds of (expert iteration; Pirnay & Grimm 2024, arXiv 2403.15180; Anthony et al. 2017):
    collect: one episode of every training scenario (generated plans, the paper hall mixed in), each
             decision searched (``uav_torchrl.search``: M candidates, greedy + tempered decoder draws,
             scored by batched rollouts); the winner is played. Kept per decision, in a TorchRL replay
             buffer: the actor's inputs, the M candidates [M, K], their scores [M] and the winner.
    learn:   minibatches from the buffer; the actor is trained to put the winner first: the winner's
             joint log-probability under the decoding (its rank order), and a listwise term, the
             cross-entropy of the softmax over the candidates' joint log-probabilities (per UAV)
             against the winner. The next round searches with the improved network.
    value:   with ``loss.value_updates > 0``, a value of joint plans (``search.PlanValue``: the
             remaining coverage rate of held goals) fitted to the rollouts' returns, sampled at every
             decision boundary of every rollout; the checkpoint saves it, and ``search_options.horizon``
             at test time cuts the rollouts there and lets it score the rest. Before each batch's
             fit, ``train/value_regret`` checks it on that batch's decisions (held out): the coverage
             score the value's pick at ``loss.value_horizon`` loses to the full rollouts' best.
The value learns from rollouts to the episode's end that hold the goals (``loss.horizon`` null,
``loss.continuation`` hold); with all the actor's coefficients 0 only the value is trained.

A ``TeamLearner`` (algorithms/team.py) that training/runner.py drives; the checkpoint records
``init_seed``, so ``load_policy(path, env, weights="fresh")`` rebuilds the untrained network. Resume
restores the network, the optimiser and the env's and search's random states, and the value with its
optimiser and samples (a few MB); the decisions' buffer is not saved (hundreds of MB at K = 32): a
resumed run refills it.
"""

from __future__ import annotations

from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler

from uav_torchrl.algorithms.base import check_section, config_schema, non_negative, positive_int, positive_number
from uav_torchrl.algorithms.team import TEAM_KEYS, TeamLearner, make_team_optimizer
from uav_torchrl.envs.goals import GOAL_KEY
from uav_torchrl.models.team import fresh_team_actor
from uav_torchrl.policies import team_policy
from uav_torchrl.search import PlanValue, Rollouts, check_search, interpolated_rate, scores_at_boundary, search_step

LISTWISE = ("per_uav", "joint")
VALUE_LOSSES = ("centred", "squared")
NLL_ON = ("all", "changed")
DIST_KEYS = ["team_map", "team_cells", ("agents", "team_obs"), ("agents", "travel"), ("agents", "goal_mask"),
             ("agents", "current_goal"), ("agents", "rank"), "team_window"]


def candidate_log_probs(actor, batch: TensorDict) -> torch.Tensor:
    """[N, M, K]: each UAV's log-probability of its goal in each candidate of a minibatch [N] (the
    actor's inputs and "candidates" [N, M, K]) under the decoding, one UAV after another."""
    td = actor[0](batch.select(*DIST_KEYS).clone(False))
    n, m, k = batch["candidates"].shape
    index = torch.arange(n, device=td.device).repeat_interleave(m)
    return actor[-1].get_dist(td[index]).log_prob(batch["candidates"].reshape(n * m, k)).reshape(n, m, k)


def winner_losses(actor, batch: TensorDict, listwise: str = "per_uav", nll_on: str = "all",
                  per_uav: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """(the winner's negative log-probability per UAV, the listwise cross-entropy) of a minibatch [N]
    holding the actor's inputs, "candidates" [N, M, K] and "winner" [N] long. The NLL is over all
    UAVs (``nll_on="all"``) or only those whose winning goal is not the greedy candidate's
    (``"changed"``: no pull towards the decoder's own greedy choices). The listwise softmax is over
    the candidates' joint log-probabilities per UAV (``"per_uav"``: the sum / K) or their sums
    (``"joint"``: the probability of the winner among the candidates under the decoding).
    ``per_uav``: ``candidate_log_probs(actor, batch)`` when already computed."""
    candidates = batch["candidates"]
    n, m, k = candidates.shape
    per_uav = candidate_log_probs(actor, batch) if per_uav is None else per_uav
    joint = per_uav.sum(-1) / k  # [N, M]
    winner = batch["winner"].long()
    rows = torch.arange(n, device=per_uav.device)
    if nll_on == "changed":
        changed = (candidates[rows, winner] != candidates[:, 0]).float()  # [N, K]
        nll = -(per_uav[rows, winner] * changed).sum() / changed.sum().clamp_min(1.0)
    else:
        nll = -joint.gather(1, winner[:, None]).mean()
    listwise = torch.nn.functional.cross_entropy(joint * (k if listwise == "joint" else 1), winner)
    return nll, listwise


def pick_winner(scores: torch.Tensor, margin: float) -> torch.Tensor:
    """[B] long: the best-scored candidate of scores [B, M], or the greedy one (0) unless the best beats
    it by more than ``margin`` (a gain within the rollouts' noise is not a better plan)."""
    best = scores.argmax(-1)
    gain = scores.gather(1, best[:, None])[:, 0] - scores[:, 0]
    return torch.where(gain > margin, best, torch.zeros_like(best))


def value_loss(value: PlanValue, groups: TensorDict, kind: str = "centred") -> torch.Tensor:
    """The plan value's loss on sample groups [G, M] (one decision's M candidates at one boundary):
    the squared error of the predicted final score (the rate's error x the share of the episode
    left); ``kind="centred"`` takes each group's mean error out first, so only the differences
    between a decision's candidates count, the only thing the search's argmax reads."""
    features = groups["features"]
    error = (value(features) - groups["rate"]) * features[..., 0]
    if kind == "centred":
        error = error - error.mean(-1, keepdim=True)
    return error.square().mean()


def horizon_regrets(scores: torch.Tensor, samples: list, boundary: int, value: PlanValue) -> torch.Tensor:
    """[4]: the coverage score lost, against the best of the full rollouts' ``scores`` [B, M] (mean over
    the B scenarios), by the candidate picked from rollouts cut at ``boundary`` and scored by the
    value, by its hand-made interpolation (``interpolated_rate``), by the last decision's rate held;
    and by the greedy candidate. NaN where no rollout reaches the boundary (the last decisions)."""
    best = scores.amax(-1)
    rates = (value, interpolated_rate, lambda f: f[:, 1])
    out = []
    for rate in rates:
        cut = scores_at_boundary(samples, boundary, rate, tuple(scores.shape))
        picked = None if cut is None else scores.gather(1, cut.argmax(-1, keepdim=True))[:, 0]
        out.append(torch.tensor(float("nan")) if picked is None else (best - picked).mean().cpu())
    out.append((best - scores[:, 0]).mean().cpu())
    return torch.stack(out)


class SelfImprove(TeamLearner):
    """The learner of the module docstring (model=team loss=self_improve)."""

    config_keys = TEAM_KEYS

    @staticmethod
    def validate(cfg: DictConfig) -> None:
        TeamLearner.validate(cfg)
        check_section(cfg, "loss", config_schema("loss/self_improve.yaml"))
        o = cfg.loss
        check_search(o.candidates, o.temperature, o.continuation, o.horizon, o.replans)
        if o.candidates < 2:
            raise ValueError(f"loss.candidates={o.candidates}: self-improvement needs at least 2 candidates per decision")
        for key in ("buffer_decisions", "minibatch_size", "updates_per_batch", "value_hidden", "value_minibatch",
                    "value_buffer", "value_horizon"):
            positive_int(f"loss.{key}", o[key])
        non_negative("loss.value_updates", o.value_updates)
        positive_number("loss.value_lr", o.value_lr)
        if o.value_updates > 0 and (o.continuation != "hold" or o.horizon is not None):
            raise ValueError("loss.value_updates > 0: the value learns from rollouts to the end that hold the goals "
                             "(loss.continuation=hold, loss.horizon=null)")
        for key in ("nll_coef", "rank_coef", "anchor_coef", "margin"):  # margin: in coverage score
            non_negative(f"loss.{key}", o[key])
        if o.listwise not in LISTWISE:
            raise ValueError(f"loss.listwise={o.listwise!r}: must be one of {LISTWISE}")
        if o.value_loss not in VALUE_LOSSES:
            raise ValueError(f"loss.value_loss={o.value_loss!r}: must be one of {VALUE_LOSSES}")
        if o.nll_on not in NLL_ON:
            raise ValueError(f"loss.nll_on={o.nll_on!r}: must be one of {NLL_ON}")

    def __init__(self, cfg: DictConfig, run_dir: str) -> None:
        self.setup(cfg, run_dir)
        self.opts = OmegaConf.to_container(cfg.loss, resolve=True)
        self.actor = fresh_team_actor(self.settings, int(cfg.seed)).to(cfg.device)
        # the trust region's reference: the decoder as it started (loss.anchor_coef > 0)
        self.anchor = (fresh_team_actor(self.settings, int(cfg.seed)).to(cfg.device).eval().requires_grad_(False)
                       if float(self.opts["anchor_coef"]) > 0 else None)
        self.weights = self.actor
        self.model_record = {**self.model_record, "init_seed": int(cfg.seed)}
        self.transform = self.env.transform
        self.rollouts = Rollouts(self.env_config, self.transform.grid, self.env.base_env)
        self.policy = team_policy(self.actor, self.eval_config, self.settings, cfg.device, seed=int(cfg.eval.seed_offset))
        self.buffer = ReplayBuffer(storage=LazyTensorStorage(int(self.opts["buffer_decisions"])), sampler=RandomSampler(),
                                   batch_size=int(self.opts["minibatch_size"]))
        self.optimizer = make_team_optimizer(cfg, self.actor.parameters())
        self.train_actor = any(float(self.opts[k]) > 0 for k in ("nll_coef", "rank_coef", "anchor_coef"))
        self.value = None
        if int(self.opts["value_updates"]) > 0:  # the value of joint plans, its optimiser and its samples
            self.value = PlanValue(int(self.opts["value_hidden"])).to(cfg.device)
            self.value_optimizer = torch.optim.Adam(self.value.parameters(), lr=float(self.opts["value_lr"]))
            self.value_buffer = ReplayBuffer(storage=LazyTensorStorage(int(self.opts["value_buffer"])),
                                             sampler=RandomSampler(), batch_size=int(self.opts["value_minibatch"]))
        self._samples, self._regrets = [], []
        self.frames_per_batch = int(cfg.collector.num_envs) * self.env_config.episode_steps
        self.total_frames = int(cfg.collector.total_frames)
        self._rng = torch.Generator().manual_seed(int(cfg.seed) + 1)
        self.title = f"team navigator (self-improvement, search M={self.opts['candidates']}), K={self.env_config.num_uavs}"

    def search(self, td: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
        """(candidates [B, M, K], scores [B, M]) of the decision env's current decision; with a value,
        its samples go to ``self._samples`` and its held-out regrets to ``self._regrets``."""
        o = self.opts
        samples = [] if self.value is not None else None
        goals, scores, _ = search_step(self.actor, self.rollouts, self.transform.tracker, td.select(*DIST_KEYS).clone(False),
                                       td, int(o["candidates"]), float(o["temperature"]), self._rng, self.every,
                                       o["continuation"], o["horizon"], o["replans"], samples=samples)
        if samples:
            self._samples.extend(samples)
            self._regrets.append(horizon_regrets(scores, samples, int(o["value_horizon"]), self.value))
        return goals, scores

    @torch.no_grad()
    def collect(self) -> tuple[TensorDict, int]:
        """One searched episode of every training scenario: the decisions [B x D] and the frames (B x T)."""
        self.actor.eval()
        td = self.env.reset()
        records = []
        while True:
            goals, scores = self.search(td)
            winner = pick_winner(scores, float(self.opts["margin"]))
            record = td.select(*DIST_KEYS).clone()
            record.update({"candidates": goals, "scores": scores, "winner": winner})
            records.append(record)
            td = self.env.step(td.set(GOAL_KEY, goals[torch.arange(goals.shape[0]), winner]))["next"]
            if bool(td["done"].all()):
                break
        self._last_score = float(td["coverage_score"].mean())
        return torch.stack(records, 1).reshape(-1), self.frames_per_batch

    def learn_value(self) -> dict[str, float]:
        """Extend the value's buffer with the batch's rollout samples (groups: one decision's M candidates
        at one boundary), then value_updates gradient steps on ``value_loss``."""
        m = int(self.opts["candidates"])
        self.value_buffer.extend(torch.cat([s.reshape(-1, m) for s in self._samples]))
        regrets = torch.stack(self._regrets)  # [decisions, 4]: value, interpolation, rate held, greedy
        self._samples, self._regrets = [], []
        losses = []
        for _ in range(int(self.opts["value_updates"])):
            loss = value_loss(self.value, self.value_buffer.sample(), self.opts["value_loss"])
            self.value_optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.value_optimizer.step()
            losses.append(float(loss.detach()))
        mean = regrets.nanmean(0)
        return {"train/value_rmse": (sum(losses) / len(losses)) ** 0.5, "train/value_regret": float(mean[0]),
                "train/interpolation_regret": float(mean[1]), "train/rate_held_regret": float(mean[2]),
                "train/greedy_regret": float(mean[3])}

    def learn(self, data: TensorDict, counters) -> dict[str, float]:
        """Extend the buffer with the batch's decisions, then updates_per_batch gradient steps."""
        self.buffer.extend(data)
        o = self.opts
        nlls, lists, anchors = [], [], []
        value_metrics = self.learn_value() if self.value is not None else {}
        self.actor.train()
        for _ in range(int(o["updates_per_batch"]) if self.train_actor else 0):
            batch = self.buffer.sample()
            per_uav = candidate_log_probs(self.actor, batch)
            nll, listwise = winner_losses(self.actor, batch, o["listwise"], o["nll_on"], per_uav)
            loss = float(o["nll_coef"]) * nll + float(o["rank_coef"]) * listwise
            if self.anchor is not None:  # the candidates' log-probabilities kept near the fresh decoder's
                with torch.no_grad():
                    reference = candidate_log_probs(self.anchor, batch)
                anchor = (per_uav - reference).square().mean()
                loss = loss + float(o["anchor_coef"]) * anchor
                anchors.append(float(anchor.detach()))
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), float(self.cfg.optim.max_grad_norm))
            self.optimizer.step()
            nlls.append(float(nll.detach()))
            lists.append(float(listwise.detach()))
        self.actor.eval()
        if counters is not None:
            counters.updates += len(nlls) + int(o["value_updates"])
        scores = data["scores"]
        extra = {"train/anchor": sum(anchors) / len(anchors)} if anchors else {}
        if nlls:
            extra.update({"train/winner_nll": sum(nlls) / len(nlls), "train/listwise": sum(lists) / len(lists)})
        return {**extra, **value_metrics,
                "train/search_gain": float((scores.amax(-1) - scores[:, 0]).mean()),
                "train/winner_is_greedy": float((data["winner"] == 0).float().mean()),
                "train/episode_coverage_score": self._last_score}

    def state(self) -> dict[str, Any]:
        """The network, the optimiser and the random streams (each batch starts from a reset: the
        env's and tracker's state beyond their streams is not needed)."""
        state = {"model": self.actor.state_dict(), "optimizer": self.optimizer.state_dict(),
                 "search_rng": self._rng.get_state(), "goal_rng": self.transform._rng.get_state(),
                 "env_rng": self.env.base_env._generator.get_state()}
        if self.value is not None:  # load_policy(..., search=M) reads "plan_value"
            state["plan_value"] = {"hidden": self.value.hidden, "state": self.value.state_dict()}
            state["value_optimizer"] = self.value_optimizer.state_dict()
            state["value_buffer"] = None  # nothing collected yet
            if len(self.value_buffer):
                stored = self.value_buffer.storage[:len(self.value_buffer)]  # the groups held, in storage order
                state["value_buffer"] = {"groups": stored.to_dict(), "shape": list(stored.batch_size),
                                         "writer": self.value_buffer.writer.state_dict()}
        return state

    def restore(self, ckpt: dict[str, Any]) -> None:
        self.actor.load_state_dict(ckpt["model"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self._rng.set_state(ckpt["search_rng"])
        self.transform._rng.set_state(ckpt["goal_rng"])
        self.env.base_env._generator.set_state(ckpt["env_rng"])
        if self.value is not None:
            self.value.load_state_dict(ckpt["plan_value"]["state"])
            self.value_optimizer.load_state_dict(ckpt["value_optimizer"])
            saved = ckpt["value_buffer"]
            if saved is None:
                return
            self.value_buffer.extend(TensorDict(saved["groups"], batch_size=saved["shape"]))  # rows 0, 1, ... as saved
            self.value_buffer.writer.load_state_dict(saved["writer"])  # then where the next batch writes

    def close(self) -> None:
        """Nothing to shut down: the decision env is stepped in this process."""

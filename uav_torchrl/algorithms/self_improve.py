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
A value of joint plans (to cut rollouts at a horizon) is not built yet: rollouts run to the end.

The class follows the one runner's learner interface (env_config, eval_config, policy, weights,
model_record, frames_per_batch, total_frames, collect, learn, state, restore, close); the module's
``validate(cfg)`` raises one-line ValueErrors. The checkpoint records ``init_seed``, so
``load_policy(path, env, weights="fresh")`` rebuilds the untrained network.
"""

from __future__ import annotations

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler

from uav_torchrl.envs.goals import GOAL_KEY
from uav_torchrl.search import Rollouts, candidates, check_search, roll_out
from uav_torchrl.envs.streams import mix64
from uav_torchrl.training import builders as B
from uav_torchrl.training.ppo import fresh_team_actor, make_team_env, team_policy, team_settings

DIST_KEYS = ["team_map", "team_cells", ("agents", "team_obs"), ("agents", "travel"), ("agents", "goal_mask"),
             ("agents", "current_goal"), ("agents", "rank"), "team_window"]
DEFAULTS = {"candidates": 16, "temperature": 0.1, "continuation": "hold", "horizon": None, "buffer_decisions": 320,
            "minibatch_size": 8, "updates_per_batch": 8, "rank_coef": 1.0}


def options(cfg: DictConfig) -> dict:
    """cfg.loss's self-improvement options with their defaults (configs/loss/self_improve.yaml)."""
    loss = OmegaConf.to_container(cfg.loss, resolve=True)
    return {k: loss.get(k, v) for k, v in DEFAULTS.items()}


def validate(cfg: DictConfig) -> None:
    """One-line ValueErrors for a self-improvement config."""
    if cfg.model.get("name") != "team":
        raise ValueError(f"loss=self_improve trains the team navigator: set model=team (model.name={cfg.model.get('name')!r})")
    o = options(cfg)
    check_search(o["candidates"], o["temperature"], o["continuation"], o["horizon"])
    if o["candidates"] < 2:
        raise ValueError(f"loss.candidates={o['candidates']}: self-improvement needs at least 2 candidates per decision")
    for key in ("buffer_decisions", "minibatch_size", "updates_per_batch"):
        if not isinstance(o[key], int) or o[key] < 1:
            raise ValueError(f"loss.{key}={o[key]!r}: must be an integer >= 1")
    if not float(o["rank_coef"]) >= 0:
        raise ValueError(f"loss.rank_coef={o['rank_coef']!r}: must be >= 0")


def winner_losses(actor, batch: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
    """(the winner's negative joint log-probability per UAV, the listwise cross-entropy) of a minibatch
    [N] holding the actor's inputs, "candidates" [N, M, K] and "winner" [N] long."""
    td = actor[0](batch.select(*DIST_KEYS).clone(False))
    n, m, k = batch["candidates"].shape
    index = torch.arange(n, device=td.device).repeat_interleave(m)
    dist = actor[-1].get_dist(td[index])
    joint = dist.log_prob(batch["candidates"].reshape(n * m, k)).sum(-1).reshape(n, m) / k  # [N, M]
    winner = batch["winner"].long()
    nll = -joint.gather(1, winner[:, None]).mean()
    listwise = torch.nn.functional.cross_entropy(joint, winner)
    return nll, listwise


class SelfImprove:
    """The learner of the module docstring, built as ``SelfImprove(cfg, run_dir)``."""

    def __init__(self, cfg: DictConfig, run_dir: str) -> None:
        validate(cfg)
        self.cfg, self.run_dir, self.opts = cfg, run_dir, options(cfg)
        self.env_config = B.make_env_config(cfg.env)
        self.eval_config = self.env_config.replace(**dict(cfg.eval.get("env") or {}))
        self.settings = team_settings(OmegaConf.to_container(cfg.model, resolve=True))
        self.actor = fresh_team_actor(self.settings, int(cfg.seed)).to(cfg.device)
        self.weights = self.actor
        self.model_record = {"name": "team", **self.settings, "init_seed": int(cfg.seed)}
        curriculum = cfg.get("curriculum") or {}
        plans = dict(fixed_plans=tuple(curriculum.get("fixed_plans", ()) or ()),
                     fixed_plan_share=float(curriculum.get("fixed_plan_share", 0.0)))
        self.env = make_team_env(self.env_config, int(cfg.collector.num_envs), int(cfg.seed), self.settings,
                                 cfg.device, **plans)
        self.transform = self.env.transform
        self.rollouts = Rollouts(self.env_config, self.transform.grid, self.env.base_env)
        self.policy = team_policy(self.actor, self.eval_config, self.settings, cfg.device, seed=int(cfg.eval.seed_offset))
        self.buffer = ReplayBuffer(storage=LazyTensorStorage(int(self.opts["buffer_decisions"])), sampler=RandomSampler(),
                                   batch_size=int(self.opts["minibatch_size"]))
        self.optimizer = torch.optim.Adam(self.actor.parameters(), lr=float(cfg.optim.lr))
        self.frames_per_batch = int(cfg.collector.num_envs) * self.env_config.episode_steps
        self.total_frames = int(cfg.collector.total_frames)
        self._rng = torch.Generator().manual_seed(int(cfg.seed) + 1)

    def search(self, td: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
        """(candidates [B, M, K], scores [B, M]) of the decision env's current decision."""
        o, b = self.opts, td.batch_size[0]
        m = int(o["candidates"])
        goals = candidates(self.actor, td.select(*DIST_KEYS).clone(False), m, float(o["temperature"]))
        index = torch.arange(b).repeat_interleave(m)
        key = mix64(torch.randint(0, 2**62, (b,), generator=self._rng))
        env, tracker = self.rollouts.copy_in(self.transform.tracker, td, index, key[index])
        scores = roll_out(env, tracker, goals.reshape(b * m, -1), self.actor, self.transform.decision_every,
                          o["continuation"], o["horizon"]).reshape(b, m)
        return goals, scores

    @torch.no_grad()
    def collect(self) -> tuple[TensorDict, int]:
        """One searched episode of every training scenario: the decisions [B x D] and the frames."""
        td = self.env.reset()
        records = []
        while True:
            goals, scores = self.search(td)
            winner = scores.argmax(-1)
            record = td.select(*DIST_KEYS).clone()
            record.update({"candidates": goals, "scores": scores, "winner": winner})
            records.append(record)
            td = self.env.step(td.set(GOAL_KEY, goals[torch.arange(goals.shape[0]), winner]))["next"]
            if bool(td["done"].all()):
                break
        data = torch.stack(records, 1).reshape(-1)
        return data, self.frames_per_batch

    def learn(self, data: TensorDict, counters) -> dict[str, float]:
        """Extend the buffer with the batch's decisions, then updates_per_batch gradient steps."""
        self.buffer.extend(data)
        o = self.opts
        nlls, lists = [], []
        self.actor.train()
        for _ in range(int(o["updates_per_batch"])):
            nll, listwise = winner_losses(self.actor, self.buffer.sample())
            loss = nll + float(o["rank_coef"]) * listwise
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), float(self.cfg.optim.get("max_grad_norm", 1.0)))
            self.optimizer.step()
            nlls.append(float(nll.detach()))
            lists.append(float(listwise.detach()))
        self.actor.eval()
        scores = data["scores"]
        return {"train/winner_nll": sum(nlls) / len(nlls), "train/listwise": sum(lists) / len(lists),
                "train/search_gain": float((scores.amax(-1) - scores[:, 0]).mean()),
                "train/winner_is_greedy": float((data["winner"] == 0).float().mean())}

    def state(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "rng": self._rng.get_state(),
                "transform_rng": self.transform._rng.get_state(), "env_rng": self.env.base_env._generator.get_state()}

    def restore(self, ckpt: dict) -> None:
        self.actor.load_state_dict(ckpt["model"])
        extra = ckpt.get("learner") or {}
        if "optimizer" in extra:
            self.optimizer.load_state_dict(extra["optimizer"])
            self._rng.set_state(extra["rng"])
            self.transform._rng.set_state(extra["transform_rng"])
            self.env.base_env._generator.set_state(extra["env_rng"])

    def close(self) -> None:
        """Nothing to shut down: the env is stepped in this process."""

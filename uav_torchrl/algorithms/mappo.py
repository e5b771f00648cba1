"""MAPPO over goal actions (``model=team loss=mappo``): the team navigator from TorchRL's parts.

    collect   whole episodes of decisions (a Collector over the batched env + GoalActions, the
              ProbabilisticActor sampling one joint goal per decision)
    learn     GAE per UAV on the centralised critic's values (each UAV's marginal coverage, or the
              team's), then loss.epochs passes of minibatches (SamplerWithoutReplacement),
              ClipPPOLoss, optim.name (adam | sgd), gradient clipping
    begin     an optional warm start (``warm_start.*``): imitate a planner's targets (imitation.py)
"""

from __future__ import annotations

import time
from typing import Any

import torch
from omegaconf import DictConfig
from torchrl._utils import timeit
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from uav_torchrl.algorithms.base import check_section, config_schema, non_negative, positive_int
from uav_torchrl.algorithms.team import TEAM_KEYS, TeamLearner, assign_credit, make_team_optimizer
from uav_torchrl.algorithms.imitation import PLANNERS
from uav_torchrl.models.team import make_team_actor, make_team_critic


def make_ppo_loss(actor, critic, *, clip_epsilon: float, entropy_coef: float, critic_coef: float, gamma: float,
                  lmbda: float, **_: Any) -> tuple[ClipPPOLoss, GAE]:
    """ClipPPOLoss on per-UAV advantages and values (under "agents") and the GAE that computes them
    (per UAV: each UAV's reward, done and centralised value)."""
    agent = lambda name: ("agents", name)  # noqa: E731
    loss = ClipPPOLoss(actor, critic, clip_epsilon=float(clip_epsilon), entropy_coeff=float(entropy_coef),
                       critic_coeff=float(critic_coef), loss_critic_type="smooth_l1", normalize_advantage=True,
                       # the advantages [N, K, 1] standardised over scenarios and UAVs together (the excluded
                       # dim is the size-1 value dim: naming it tells TorchRL the extra dims are meant)
                       normalize_advantage_exclude_dims=(-1,))
    keys = dict(advantage=agent("advantage"), value_target=agent("value_target"), value=agent("state_value"))
    loss.set_keys(action=agent("goal"), sample_log_prob=agent("goal_log_prob"), **keys)
    # deactivate_vmap: the critic's attention has no vmap batching rule on the CPU (a warning, and slower)
    gae = GAE(gamma=float(gamma), lmbda=float(lmbda), value_network=critic, average_gae=False, deactivate_vmap=True)
    gae.set_keys(reward=agent("reward"), done=agent("done"), terminated=agent("terminated"), **keys)
    return loss, gae


def ppo_update(loss: ClipPPOLoss, optimizer, rb: ReplayBuffer, epochs: int, max_grad_norm: float) -> dict:
    """``epochs`` passes over the batch in ``rb``; returns the mean of the logged loss terms."""
    terms: dict[str, list[float]] = {}
    for _ in range(epochs):
        for minibatch in rb:
            with timeit("update"):
                out = loss(minibatch)
                total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
                optimizer.zero_grad(set_to_none=True)
                total.backward()
                grad = torch.nn.utils.clip_grad_norm_(loss.parameters(), max_grad_norm)
                optimizer.step()
            for name in ("loss_objective", "loss_critic", "loss_entropy", "entropy", "clip_fraction", "kl_approx"):
                terms.setdefault(name, []).append(float(out[name].detach()))
            terms.setdefault("grad_norm", []).append(float(grad))
    return {k: sum(v) / len(v) for k, v in terms.items()}


def load_team_weights(actor, path: str, settings: dict) -> None:
    """Load a team checkpoint's network into ``actor``; ValueError in one line when the file is not a
    team checkpoint or its network's settings differ from ``settings``."""
    from uav_torchrl.checkpoint import load_checkpoint
    from uav_torchrl.models.team import team_settings

    ckpt = load_checkpoint(path)
    model_cfg = ckpt.get("model_cfg") or {}
    if model_cfg.get("name") != "team":
        raise ValueError(f"warm_start.from_checkpoint={path!r}: not a team navigator checkpoint")
    theirs = team_settings(model_cfg)
    differ = sorted(k for k in settings if theirs.get(k) != settings[k])
    if differ:
        raise ValueError(f"warm_start.from_checkpoint={path!r}: its model.{differ[0]}={theirs.get(differ[0])!r}, "
                         f"this run's is {settings[differ[0]]!r}")
    actor.load_state_dict(ckpt["model"])


class MAPPO(TeamLearner):
    """MAPPO over goal actions (module docstring)."""

    config_keys = (*TEAM_KEYS, "warm_start")

    @staticmethod
    def validate(cfg: DictConfig) -> None:
        TeamLearner.validate(cfg)
        check_section(cfg, "loss", config_schema("loss/mappo.yaml"))
        for key in ("epochs", "minibatch_size"):
            positive_int(f"loss.{key}", cfg.loss[key])
        for key in ("clip_epsilon", "entropy_coef", "critic_coef", "gamma", "lmbda"):
            non_negative(f"loss.{key}", cfg.loss[key])
        warm = cfg.get("warm_start") or {}
        if not isinstance(warm.get("decisions", 0), int) or warm.get("decisions", 0) < 0:
            raise ValueError(f"warm_start.decisions={warm.get('decisions')!r}: must be an integer >= 0 (0: no warm start)")
        if warm.get("decisions", 0) and warm.get("planner", "greedy") not in PLANNERS:
            raise ValueError(f"warm_start.planner={warm.get('planner')!r}: allowed values are {', '.join(PLANNERS)}")

    def __init__(self, cfg: DictConfig, run_dir: str) -> None:
        self.setup(cfg, run_dir)
        device = cfg.device
        self.actor = make_team_actor(self.settings).to(device)
        self.critic = make_team_critic(self.settings).to(device)
        self.make_collector(self.actor)
        decisions_per_batch = cfg.collector.frames_per_batch // self.every
        self.rb = ReplayBuffer(storage=LazyTensorStorage(decisions_per_batch, device=device),
                               sampler=SamplerWithoutReplacement(), batch_size=int(cfg.loss.minibatch_size))
        self.loss, self.gae = make_ppo_loss(self.actor, self.critic, **cfg.loss)
        self.optimizer = make_team_optimizer(cfg, self.loss.parameters())
        self.title = f"team navigator (MAPPO, goal actions), K={self.env_config.num_uavs}"

    def begin(self, progress: bool) -> dict[str, Any]:
        """warm_start.from_checkpoint: start from that team checkpoint's network; warm_start.decisions > 0:
        imitate a planner's targets (imitation.py) before PPO. Returns their log."""
        w = self.cfg.get("warm_start") or {}
        log = {}
        if w.get("from_checkpoint"):
            load_team_weights(self.actor, str(w.from_checkpoint), self.settings)
            self.collector.update_policy_weights_()
            log["from_checkpoint"] = str(w.from_checkpoint)
        if int(w.get("decisions", 0)) <= 0:
            return {"warm_start": log} if log else {}
        from uav_torchrl.algorithms.imitation import imitate, imitation_data

        planner = str(w.get("planner", "greedy"))
        generator = torch.Generator().manual_seed(int(self.cfg.seed))
        started = time.perf_counter()
        data = imitation_data(self.make_env(self.cfg.seed + 7919), int(w.decisions), generator, progress=progress,
                              planner=planner, milp_time_limit_s=float(w.get("milp_time_limit_s", 20.0)))
        losses = imitate(self.actor, data, int(w.epochs), int(w.batch_size), float(w.lr), generator, progress=progress)
        self.collector.update_policy_weights_()
        return {"warm_start": {**log, "decisions": int(w.decisions), "planner": planner, "loss_per_epoch": losses,
                               "time_s": time.perf_counter() - started}}

    def learn(self, data, counters) -> dict[str, float]:
        """GAE on the batch [num_envs, decisions], then the PPO epochs over it."""
        assign_credit(data, self.credit)
        with torch.no_grad(), timeit("gae"):
            self.gae(data)
        self.rb.extend(data.reshape(-1))
        epochs = int(self.cfg.loss.epochs)
        terms = ppo_update(self.loss, self.optimizer, self.rb, epochs, float(self.cfg.optim.max_grad_norm))
        counters.updates += epochs * len(self.rb) // int(self.cfg.loss.minibatch_size)
        self.collector.update_policy_weights_()
        return self.batch_metrics(data, terms, counters)

    def state(self) -> dict[str, Any]:
        return {"model": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "optimizer": self.optimizer.state_dict(), "sampler": dict(self.rb.sampler.state_dict()),
                **self.env_state()}

    def restore(self, ckpt: dict[str, Any]) -> None:
        self.actor.load_state_dict(ckpt["model"])
        self.critic.load_state_dict(ckpt["critic"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.rb.sampler.load_state_dict(ckpt["sampler"])  # its next permutation, if already drawn
        self.restore_env_state(ckpt)
        self.collector.update_policy_weights_()

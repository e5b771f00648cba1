"""What the team navigator's learners (mappo.py, goal_dqn.py, self_improve.py) share: the checks of model=team, the
decision env and its collector, the greedy policy on the plain env, the credit of each UAV.

Frames are scenario-slots, as for every learner: one decision is ``model.decision_every`` frames.
"""

from __future__ import annotations

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector

from uav_torchrl.algorithms import parts as P
from uav_torchrl.algorithms.base import Learner, positive_int, positive_number
from uav_torchrl.models.team import TEAM_DEFAULTS, team_settings
from uav_torchrl.policies import team_policy

CREDITS = ("marginal", "team")
TRACKER_FIELDS = ("rank", "covered_count", "covered_now", "steps", "goal")  # GoalActions' TeamTracker
# what every team learner reads of the config (training/config_keys.py)
TEAM_KEYS = ("loss", "model", "curriculum.fixed_plans", "curriculum.fixed_plan_share", "optim.name", "optim.lr",
             "optim.max_grad_norm", "optim.momentum")


def assign_credit(data, credit: str) -> None:
    """("agents", "reward"): each UAV's marginal contribution (as GoalActions writes it) or, for
    credit="team", the team's reward shared by all UAVs."""
    if credit == "team":
        reward = data.get(("next", "reward"))
        data.set(("next", "agents", "reward"), reward.unsqueeze(-2).expand_as(data.get(("next", "agents", "reward"))).clone())


def make_team_optimizer(cfg: DictConfig, params) -> torch.optim.Optimizer:
    """optim.name (adam | sgd) at optim.lr (optim.momentum for sgd)."""
    kwargs = {"momentum": float(cfg.optim.momentum)} if cfg.optim.name == "sgd" and "momentum" in cfg.optim else {}
    return P.make_optimizer(cfg.optim.name, params, float(cfg.optim.lr), **kwargs)


class TeamLearner(Learner):
    """The parts every team learner builds alike (``setup``) and its collect / metrics."""

    config_keys = TEAM_KEYS

    @staticmethod
    def validate(cfg: DictConfig) -> None:
        env_config = P.make_env_config(cfg.env)
        if env_config.action_mode != "discrete":
            raise ValueError(f"env.action_mode={env_config.action_mode!r}: goal actions fly discrete moves; use discrete")
        model = cfg.get("model") or {}
        if model.get("name") != "team":
            raise ValueError(f"loss={cfg.loss.name} trains the team navigator: set model=team "
                             f"(model.name is {model.get('name')!r})")
        unknown = sorted(set(model) - set(TEAM_DEFAULTS) - {"name", "credit"})
        if unknown:
            raise ValueError(f"model.{unknown[0]}: not a setting of model=team (its settings: "
                             f"{', '.join(sorted(TEAM_DEFAULTS))}, credit)")
        s = team_settings(model)
        for key in ("decision_every", "cell_stride", "dim", "heads", "conv_channels"):
            positive_int(f"model.{key}", s[key])
        if s["dim"] % s["heads"]:
            raise ValueError(f"model.dim={s['dim']}: must be a multiple of model.heads={s['heads']}")
        if model.get("credit", "marginal") not in CREDITS:
            raise ValueError(f"model.credit={model.get('credit')!r}: allowed values are {', '.join(CREDITS)}")
        c, steps = cfg.collector, env_config.episode_steps
        if c.frames_per_batch % (c.num_envs * s["decision_every"]):
            raise ValueError(f"collector.frames_per_batch={c.frames_per_batch}: must be a multiple of collector.num_envs "
                             f"x model.decision_every = {c.num_envs * s['decision_every']} (frames are scenario-slots)")
        if steps % s["decision_every"]:
            raise ValueError(f"model.decision_every={s['decision_every']}: must divide env.episode_steps={steps}")
        if cfg.optim.name not in ("adam", "sgd"):
            raise ValueError(f"optim.name={cfg.optim.name!r}: unknown; available: adam, sgd")
        for key in ("lr", "max_grad_norm"):
            positive_number(f"optim.{key}", cfg.optim[key])

    def setup(self, cfg: DictConfig, run_dir: str) -> None:
        """The env configs, the team settings, the plan mix and the decision env of cfg."""
        self.cfg, self.run_dir = cfg, run_dir
        self.env_config = P.make_env_config(cfg.env)
        self.eval_config = self.env_config.replace(**dict(cfg.eval.get("env") or {}))
        self.settings = team_settings(OmegaConf.to_container(cfg.model, resolve=True))
        self.every = self.settings["decision_every"]
        curriculum = cfg.get("curriculum") or {}
        self.plans = dict(fixed_plans=tuple(curriculum.get("fixed_plans", ()) or ()),
                          fixed_plan_share=float(curriculum.get("fixed_plan_share", 0.0)))
        self.env = self.make_env(cfg.seed)
        self.model_record = {"name": "team", **self.settings}
        self.credit = str(cfg.model.get("credit", "marginal"))

    def make_env(self, seed: int):
        """A decision env of the run's config, plan mix and settings, seeded with ``seed``."""
        return P.make_env(self.env_config, self.cfg.collector.num_envs, self.cfg.device, seed,
                          goals=(self.every, self.settings["cell_stride"]), **self.plans)

    def make_collector(self, policy) -> None:
        """A Collector of decisions over self.env (frames counted as scenario-slots), and the greedy
        policy of ``self.actor`` on the plain env."""
        c = self.cfg.collector
        self.collector = Collector(self.env, policy, frames_per_batch=c.frames_per_batch // self.every,
                                   total_frames=-(-c.total_frames // self.every), device=self.cfg.device,
                                   auto_register_policy_transforms=False)
        self.batches = iter(self.collector)
        self.total_frames = self.collector.total_frames * self.every
        self.policy = team_policy(self.actor, self.eval_config, self.settings, self.cfg.device,
                                  seed=int(self.cfg.eval.seed_offset))
        self.weights = self.actor

    def env_state(self) -> dict:
        """The collector's and the decision env's state (the base env's, the GoalActions tracker and
        its random stream), so a resumed run continues exactly."""
        goals = self.env.transform
        return {"collector_state": P.collector_state(self.collector, self.env), "goal_rng": goals._rng.get_state(),
                "tracker": {f: getattr(goals.tracker, f).clone() for f in TRACKER_FIELDS}}

    def restore_env_state(self, ckpt: dict) -> None:
        P.restore_collector_state(self.collector, self.env, ckpt["collector_state"])
        goals = self.env.transform
        goals._rng.set_state(ckpt["goal_rng"])
        for name, value in ckpt["tracker"].items():
            setattr(goals.tracker, name, value.clone())

    def collect(self):
        data = next(self.batches)
        return data, data.numel() * self.every

    def batch_metrics(self, data, terms: dict, counters) -> dict[str, float]:
        nxt = data["next"]
        done = nxt["done"].squeeze(-1)
        metrics = {f"train/{k}": v for k, v in terms.items()}
        metrics["train/coverage"] = nxt["coverage"].mean().item()
        if done.any():
            metrics["train/episode_coverage_score"] = nxt["coverage_score"][done].mean().item()
            counters.history["train"].append({"frames": counters.frames,
                                              "coverage_score": metrics["train/episode_coverage_score"]})
        return metrics

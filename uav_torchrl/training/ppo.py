"""The team navigator's loop (``train_team``), and MAPPO over goal actions from TorchRL's parts (``loss=mappo``).

    collect whole episodes of decisions (Collector over the batched env + GoalActions, the
    ProbabilisticActor sampling one joint goal per decision)
    -> GAE per UAV on the centralised critic's values (each UAV's marginal coverage, or the team's)
    -> ppo_epochs passes of minibatches (SamplerWithoutReplacement), ClipPPOLoss, Adam, clipping
    -> validate (greedy, validation seeds, the plain env through GoalPolicy), keep the best,
       checkpoint; at the end the final evaluation on the test seeds.
An optional warm start (``warm_start.*``) first imitates a planner's targets (greedy or the GA).
Frames are scenario-slots, as in the DQN loop: one decision is ``team.decision_every`` frames.
The loop itself (``train_team``) takes the learner's parts: MAPPO's (``build_ppo``) or the DQN's over
the same goals (``training/goal_dqn.py``, ``loss=goal_dqn``).
"""

from __future__ import annotations

import time
from functools import partial
from dataclasses import dataclass
from typing import Any, Callable

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModule
from torchrl._utils import timeit
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import TransformedEnv
from torchrl.modules import ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from uav_torchrl.envs import UAVNavigationEnv
from uav_torchrl.envs.shaping import mix_plan_pool
from uav_torchrl.envs.goals import GOAL_KEY, GoalActions, GoalPolicy
from uav_torchrl.models.team import ExclusiveCategorical, TeamActor, TeamCritic
from uav_torchrl.objectives import get_loss_entry
from uav_torchrl.training import builders as B
from uav_torchrl.training.phases import (
    RunCounters, StopSignals, finish_run, log_metrics, make_run_logger, next_multiple, positive_int, progress_bar,
    run_record, select_best, start_run, stopped_in_training, validate_and_select, validate_common, write_checkpoint,
)

ACTOR_KEYS = ["team_map", "team_cells", ("agents", "team_obs"), ("agents", "travel"), ("agents", "goal_mask"),
              ("agents", "current_goal")]
CRITIC_KEYS = ["team_map", "team_cells", ("agents", "team_obs")]
LOG_PROB_KEY = ("agents", "goal_log_prob")
# a field missing from a checkpoint's model_cfg (saved before it existed) takes its value here, which is
# what that checkpoint ran with; configs/model/team.yaml has the shipped settings
TEAM_DEFAULTS = {"decision_every": 10, "cell_stride": 2, "dim": 64, "heads": 4, "conv_channels": 16,
                 "attention": True, "repulsion": True, "gain": True, "kept_goals": False,
                 "gain_init": 30.0}
CREDITS = ("marginal", "team")


def team_settings(model_cfg: dict) -> dict:
    """The team model's settings (configs/model/team.yaml) with their defaults."""
    return {k: model_cfg.get(k, v) for k, v in TEAM_DEFAULTS.items()}


def make_team_actor(settings: dict, log_prob: bool = True) -> ProbabilisticActor:
    """The goal policy: TeamActor logits -> ExclusiveCategorical -> ("agents", "goal") and its log-prob."""
    net = TeamActor(settings["dim"], settings["heads"], settings["conv_channels"], settings["cell_stride"],
                    settings["attention"], settings["gain_init"])
    module = TensorDictModule(net, in_keys=ACTOR_KEYS, out_keys=[("agents", "goal_logits"), ("agents", "repulsion"),
                                                                ("agents", "gain_weight"), ("agents", "arrival")])
    dist_keys = {"logits": ("agents", "goal_logits"), "rank": ("agents", "rank"), "repulsion": ("agents", "repulsion")}
    if settings["gain"]:
        dist_keys.update(gain_weight=("agents", "gain_weight"), arrival=("agents", "arrival"), window="team_window",
                         cells="team_cells")
        if settings["kept_goals"]:
            dist_keys.update(current_goal=("agents", "current_goal"))
    return ProbabilisticActor(
        module, in_keys=dist_keys, out_keys=[GOAL_KEY],
        distribution_class=partial(ExclusiveCategorical, kernel=net.kernel if settings["repulsion"] else None),
        return_log_prob=log_prob,
        log_prob_key=LOG_PROB_KEY,
    )


WEIGHTS = ("trained", "fresh")


def init_seed(ckpt: dict) -> int:
    """The seed the checkpoint's network was initialised from: model_cfg["init_seed"] where recorded,
    else the run's seed (cfg.seed: train_team seeds torch with it and builds the actor before any
    other draw from torch's global generator)."""
    seed = ckpt["model_cfg"].get("init_seed", (ckpt.get("cfg") or {}).get("seed"))
    if seed is None:
        raise ValueError("weights='fresh': the checkpoint records neither model_cfg.init_seed nor cfg.seed")
    return int(seed)


def fresh_team_actor(settings: dict, seed: int, log_prob: bool = True) -> ProbabilisticActor:
    """make_team_actor with the weights that torch.manual_seed(seed) gives (torch's global random
    state is left as it was)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return make_team_actor(settings, log_prob)


def load_team_policy(ckpt: dict, env, path: str = "checkpoint", *, search: int = 1, weights: str = "trained",
                     search_options: dict | None = None) -> GoalPolicy:
    """The greedy team navigator of a checkpoint as a move policy of ``env`` (any K, floor plan and
    observation mode; action_mode must be discrete), in eval mode with gradients off.

    weights="fresh": the same network with the weights it was initialised with (``init_seed``), so
    the learning can be measured against its own decoder. search=M > 1: per-decision search over M
    candidates (``uav_torchrl.search.SearchPolicy``; search_options: temperature, continuation, horizon)."""
    if env.config.action_mode != "discrete":
        raise ValueError(f"checkpoint {path!r} is a team navigator: it flies discrete moves; "
                         f"the env has action_mode={env.config.action_mode!r}")
    if weights not in WEIGHTS:
        raise ValueError(f"weights={weights!r}: must be one of {WEIGHTS}")
    settings = team_settings(ckpt["model_cfg"])
    if weights == "fresh":
        actor = fresh_team_actor(settings, init_seed(ckpt), log_prob=False)
    else:
        actor = make_team_actor(settings, log_prob=False)  # acting only
        try:
            actor.load_state_dict(ckpt["model"])
        except RuntimeError as exc:
            first = str(exc).strip().splitlines()[-1].strip()
            raise ValueError(f"checkpoint {path!r}: its weights do not fit this version's team network ({first})") from None
    actor.eval().requires_grad_(False)
    if search != 1 or search_options:
        from uav_torchrl.search import SearchPolicy

        return SearchPolicy(actor.to(env.device), env, settings["decision_every"], settings["cell_stride"],
                            num_candidates=search, **(search_options or {}))
    return GoalPolicy(actor.to(env.device), env, settings["decision_every"], settings["cell_stride"])


def make_team_critic(settings: dict) -> ValueOperator:
    net = TeamCritic(settings["dim"], settings["heads"], settings["conv_channels"], settings["cell_stride"],
                     settings["attention"])
    return ValueOperator(net, in_keys=CRITIC_KEYS, out_keys=[("agents", "state_value")])


def make_team_env(config, num_envs: int, seed: int, settings: dict, device: str = "cpu", *,
                  fixed_plans: tuple[str, ...] = (), fixed_plan_share: float = 0.0) -> TransformedEnv:
    """The batched env whose steps are decisions (GoalActions), seeded like every other env; the DQN
    loop's plan curriculum (a share of the generated pool replaced by fixed plans)."""
    base = UAVNavigationEnv(config, num_envs=num_envs, device=device, seed=seed)
    if fixed_plan_share > 0 and fixed_plans:
        mix_plan_pool(base, list(fixed_plans), fixed_plan_share)
    transform = GoalActions(base, settings["decision_every"], settings["cell_stride"])
    transform.set_seed(seed)
    return TransformedEnv(base, transform)


def team_policy(actor: ProbabilisticActor, config, settings: dict, device: str = "cpu", seed: int = 0) -> GoalPolicy:
    """The actor as a move policy of the plain env (evaluation, rendering, figures). For generated
    halls, ``seed`` must be the first evaluation seed: evaluate_policy's env draws its pool from it."""
    template = UAVNavigationEnv(config, num_envs=1, device=device, seed=seed)
    return GoalPolicy(actor, template, settings["decision_every"], settings["cell_stride"])


def assign_credit(data, credit: str) -> None:
    """("agents", "reward") for GAE: each UAV's marginal contribution (as GoalActions writes it) or,
    for credit="team", the team's reward shared by all UAVs."""
    if credit == "team":
        reward = data.get(("next", "reward"))
        data.set(("next", "agents", "reward"), reward.unsqueeze(-2).expand_as(data.get(("next", "agents", "reward"))).clone())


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


# ------------------------------------------------------------------ set-up
def validate_team(cfg: DictConfig) -> None:
    """The common checks, then those of every team learner: one-line ValueErrors naming the key."""
    validate_common(cfg)
    env_config = B.make_env_config(cfg.env)
    if env_config.action_mode != "discrete":
        raise ValueError(f"env.action_mode={env_config.action_mode!r}: goal actions fly discrete moves; use discrete")
    model = cfg.get("model") or {}
    if model.get("name") != "team":
        raise ValueError(f"model.name={model.get('name')!r}: loss={cfg.loss.name} trains the team navigator (model=team)")
    s = team_settings(model)
    for key in ("decision_every", "cell_stride", "dim", "heads", "conv_channels"):
        positive_int(f"model.{key}", s[key])
    if s["dim"] % s["heads"]:
        raise ValueError(f"model.dim={s['dim']}: must be a multiple of model.heads={s['heads']}")
    if model.get("credit", "marginal") not in CREDITS:
        raise ValueError(f"model.credit={model.get('credit')!r}: allowed values are {', '.join(CREDITS)}")
    c, steps = cfg.collector, env_config.episode_steps
    if c.frames_per_batch % (c.num_envs * s["decision_every"]):
        raise ValueError(f"collector.frames_per_batch={c.frames_per_batch}: must be a multiple of collector.num_envs x "
                         f"model.decision_every = {c.num_envs * s['decision_every']} (frames are scenario-slots)")
    if steps % s["decision_every"]:
        raise ValueError(f"model.decision_every={s['decision_every']}: must divide env.episode_steps={steps}")
    if float((cfg.get("curriculum") or {}).get("random_start_fraction", 0.0)) > 0:
        raise ValueError("curriculum.random_start_fraction: not available with model=team (the team navigator "
                         "trains on the configured take-off)")
    warm = cfg.get("warm_start") or {}
    if not isinstance(warm.get("decisions", 0), int) or warm.get("decisions", 0) < 0:
        raise ValueError(f"warm_start.decisions={warm.get('decisions')!r}: must be an integer >= 0 (0: no warm start)")


def non_negative(cfg: DictConfig, *keys: str) -> None:
    """cfg.loss[key] must be a number >= 0 for each key: else a one-line ValueError naming it."""
    for key in keys:
        value = cfg.loss[key]
        if not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0:
            raise ValueError(f"loss.{key}={value!r}: must be a number >= 0")


def validate_ppo(cfg: DictConfig) -> None:
    """validate_team, then MAPPO's own loss settings."""
    validate_team(cfg)
    for key in ("epochs", "minibatch_size"):
        positive_int(f"loss.{key}", cfg.loss[key])
    non_negative(cfg, "clip_epsilon", "entropy_coef", "critic_coef", "gamma", "lmbda")


@dataclass
class PPOParts:
    """Everything build_ppo makes (TorchRL parts). What ``train_team`` uses of a learner's parts:
    env_config, eval_config, settings, plans, actor (the goal policy's ProbabilisticActor, whose
    weights are the checkpoint's "model"), collector, policy (the greedy GoalPolicy), model_record,
    and the methods learn, state and restore."""

    env_config: Any
    eval_config: Any
    settings: dict
    env: TransformedEnv
    actor: ProbabilisticActor
    critic: ValueOperator
    collector: Collector
    rb: ReplayBuffer
    loss: ClipPPOLoss
    gae: GAE
    optimizer: torch.optim.Optimizer
    policy: GoalPolicy
    model_record: dict
    plans: dict  # the curriculum's plan mix (the warm start's env gets the same)

    def learn(self, data, cfg: DictConfig, counters: RunCounters) -> dict:
        """The update phase of a collected batch: GAE, then the PPO epochs; returns the logged terms."""
        self.rb.extend(advantages(self, data, cfg.model.get("credit", "marginal")))
        terms = ppo_update(self.loss, self.optimizer, self.rb, int(cfg.loss.epochs), float(cfg.optim.max_grad_norm))
        counters.updates += int(cfg.loss.epochs) * len(self.rb) // int(cfg.loss.minibatch_size)
        return terms

    def state(self) -> dict:
        """What checkpoint.pt holds beyond the run record and counters."""
        return {"model": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "optimizer": self.optimizer.state_dict()}

    def restore(self, resume: dict) -> None:
        """Weights, optimizer and RNG of a checkpoint (the collector starts fresh episodes: resume is
        not bit-exact for this loop, each batch being whole episodes)."""
        self.actor.load_state_dict(resume["model"])
        self.critic.load_state_dict(resume["critic"])
        self.optimizer.load_state_dict(resume["optimizer"])
        torch.set_rng_state(resume["rng"]["torch"])


@dataclass
class TeamSetup:
    """What every team learner builds alike from cfg (``team_setup``)."""

    env_config: Any
    eval_config: Any
    settings: dict
    plans: dict  # the curriculum's plan mix (the warm start's env gets the same)
    env: TransformedEnv  # the decision env (GoalActions) of the collector


def team_setup(cfg: DictConfig) -> TeamSetup:
    """The env configs, the team settings, the plan mix and the collector's decision env of cfg."""
    env_config = B.make_env_config(cfg.env)
    settings = team_settings(OmegaConf.to_container(cfg.model, resolve=True))
    curriculum = cfg.get("curriculum") or {}
    plans = dict(fixed_plans=tuple(curriculum.get("fixed_plans", ()) or ()),
                 fixed_plan_share=float(curriculum.get("fixed_plan_share", 0.0)))
    env = make_team_env(env_config, cfg.collector.num_envs, cfg.seed, settings, cfg.device, **plans)
    eval_config = env_config.replace(**dict(cfg.eval.get("env") or {}))
    return TeamSetup(env_config, eval_config, settings, plans, env)


def team_collector(setup: TeamSetup, policy, cfg: DictConfig) -> Collector:
    """A Collector of decisions over setup.env: frames (scenario-slots) counted as decisions."""
    every = setup.settings["decision_every"]
    return Collector(setup.env, policy, frames_per_batch=cfg.collector.frames_per_batch // every,
                     total_frames=-(-cfg.collector.total_frames // every), device=cfg.device,
                     auto_register_policy_transforms=False)


def build_ppo(cfg: DictConfig, run_dir: str) -> PPOParts:
    """The decision env, actor, critic, collector, on-policy buffer, loss and optimizer of cfg."""
    t, device = team_setup(cfg), cfg.device
    settings = t.settings
    actor, critic = make_team_actor(settings).to(device), make_team_critic(settings).to(device)
    collector = team_collector(t, actor, cfg)
    decisions_per_batch = cfg.collector.frames_per_batch // settings["decision_every"]
    rb = ReplayBuffer(storage=LazyTensorStorage(decisions_per_batch, device=device),
                      sampler=SamplerWithoutReplacement(), batch_size=int(cfg.loss.minibatch_size))
    loss, gae = get_loss_entry(cfg.loss.name).build(actor, critic, **cfg.loss)
    optimizer = torch.optim.Adam(loss.parameters(), lr=float(cfg.optim.lr))
    env_config, eval_config, env, plans = t.env_config, t.eval_config, t.env, t.plans
    return PPOParts(env_config, eval_config, settings, env, actor, critic, collector, rb, loss, gae, optimizer,
                    team_policy(actor, eval_config, settings, device, seed=int(cfg.eval.seed_offset)),
                    {"name": "team", **settings}, plans)


def warm_start(p, cfg: DictConfig, progress: bool) -> dict:
    """warm_start.*: imitate a planner's targets (training/imitation.py) before PPO; returns its log."""
    from uav_torchrl.training.imitation import imitate, imitation_data

    w = cfg.warm_start
    planner = str(w.get("planner", "greedy"))
    generator = torch.Generator().manual_seed(int(cfg.seed))
    started = time.perf_counter()
    env = make_team_env(p.env_config, cfg.collector.num_envs, cfg.seed + 7919, p.settings, cfg.device, **p.plans)
    data = imitation_data(env, int(w.decisions), generator, progress=progress, planner=planner)
    losses = imitate(p.actor, data, int(w.epochs), int(w.batch_size), float(w.lr), generator, progress=progress)
    return {"decisions": int(w.decisions), "planner": planner, "loss_per_epoch": losses,
            "time_s": time.perf_counter() - started}


# ------------------------------------------------------------------ collect, update, checkpoint
def advantages(p: PPOParts, data, credit: str):
    """GAE (per UAV) on a batch [num_envs, decisions]; returns it flat for the on-policy buffer."""
    assign_credit(data, credit)
    with torch.no_grad(), timeit("gae"):
        p.gae(data)
    return data.reshape(-1)


def batch_metrics(data, terms: dict, counters: RunCounters) -> dict[str, float]:
    nxt = data["next"]
    done = nxt["done"].squeeze(-1)
    metrics = {f"train/{k}": v for k, v in terms.items()}
    metrics.update({"train/coverage": nxt["coverage"].mean().item(), "train/updates": counters.updates,
                    "train/frames_per_s": counters.frames_per_s()})
    if done.any():
        metrics["train/episode_coverage_score"] = nxt["coverage_score"][done].mean().item()
        counters.history["train"].append({"frames": counters.frames,
                                          "coverage_score": metrics["train/episode_coverage_score"]})
    return metrics


def validate_team_policy(p, cfg: DictConfig, seeds: list[int], counters: RunCounters, metrics: dict) -> None:
    """phases.validate_and_select of the greedy team policy (the actor in eval mode; keep-best keeps its weights)."""
    p.actor.eval()
    validate_and_select(p.policy, p.eval_config, seeds, cfg.device, counters.frames, metrics, counters,
                        p.actor if cfg.eval.get("keep_best", False) else None)
    p.actor.train()


# ------------------------------------------------------------------ the loop
def train_ppo(cfg: DictConfig, run_dir: str, *, stop_after_batches: int | None = None, progress: bool = True) -> dict:
    """MAPPO over goal actions (module docstring); metrics as the DQN loop's."""
    return train_team(cfg, run_dir, validate_ppo, build_ppo, "MAPPO", stop_after_batches=stop_after_batches,
                      progress=progress)


def train_team(cfg: DictConfig, run_dir: str, validate: Callable, build: Callable, learner: str, *,
               stop_after_batches: int | None = None, progress: bool = True) -> dict:
    """The team navigator's loop over the phases: validate(cfg), build(cfg, run_dir) -> the learner's
    parts (see PPOParts), then collect, parts.learn, validate and select, checkpoint, final evaluation."""
    validate(cfg)
    resume = start_run(cfg, run_dir)
    p = build(cfg, run_dir)
    counters = RunCounters.resumed(resume)
    warm = None
    if resume is not None:
        p.restore(resume)
    elif int((cfg.get("warm_start") or {}).get("decisions", 0)) > 0:
        warm = warm_start(p, cfg, progress)
        p.collector.update_policy_weights_()
    logger = make_run_logger(cfg, run_dir)
    record = run_record(cfg, p.env_config, p.model_record)
    every = p.settings["decision_every"]
    eval_seeds = [cfg.eval.seed_offset + i for i in range(cfg.eval.num_seeds)]
    if counters.frames == 0:  # the initial policy (the decoder's planner, or the warm start's): a keep-best candidate
        metrics: dict[str, float] = {}
        validate_team_policy(p, cfg, eval_seeds, counters, metrics)
        if warm is not None:
            warm["validation_coverage_score"] = metrics["eval/coverage_score"]
        log_metrics(logger, metrics, 0)
    next_eval = next_multiple(counters.frames, cfg.eval.every_frames)
    next_ckpt = next_multiple(counters.frames, cfg.checkpoint.every_frames)
    total_frames = p.collector.total_frames * every
    stop = StopSignals()
    bar, quiet_bar = progress_bar(total_frames, counters.frames, progress)
    timeit.erase()
    batches, batches_this_call, counters.started = iter(p.collector), 0, time.perf_counter()
    try:
        while counters.frames < total_frames:
            with timeit("collect"):
                data = next(batches)
            counters.frames += data.numel() * every
            counters.batches += 1
            batches_this_call += 1
            terms = p.learn(data, cfg, counters)
            p.collector.update_policy_weights_()
            with timeit("log"):
                metrics = batch_metrics(data, terms, counters)
                if counters.frames >= next_eval or counters.frames >= total_frames:
                    validate_team_policy(p, cfg, eval_seeds, counters, metrics)
                    next_eval += cfg.eval.every_frames
                log_metrics(logger, metrics, counters.frames)
                bar.update(data.numel() * every)
                bar.set_postfix({k.split("/")[1][:8]: f"{v:.3f}" for k, v in metrics.items()
                                 if k in ("train/coverage", "train/entropy", "eval/coverage_score")})
            interrupted = stop.requested or (stop_after_batches is not None and batches_this_call >= stop_after_batches)
            if counters.frames >= next_ckpt or interrupted:
                write_checkpoint(run_dir, record, counters, p.state())
                next_ckpt = next_multiple(counters.frames, cfg.checkpoint.every_frames)
            if interrupted:
                bar.close()
                p.collector.shutdown()
                return stopped_in_training(stop, run_dir, counters.frames, total_frames, logger)
        train_time_s = counters.train_time_s()
        write_checkpoint(run_dir, record, counters, p.state())
        p.collector.shutdown()
    except BaseException:
        stop.restore()
        raise
    finally:
        bar.close()
        quiet_bar.close()
    run_info = {"frames": counters.frames, "updates": counters.updates, "train_time_s": train_time_s,
                "loss": cfg.loss.name, "decisions": counters.frames // every}
    if warm is not None:
        run_info["warm_start"] = warm
    if counters.best is not None:
        run_info["selected"] = select_best(counters.best, p.actor, record, "model", run_dir)
    p.actor.eval()
    return finish_run(
        p.policy, p.eval_config, cfg, cfg.device, run_dir, logger, counters.history, run_info=run_info,
        title=f"team navigator ({learner}, goal actions), K={p.env_config.num_uavs}",
        logged=("coverage_score", "fairness", "mean_sinr_db", "episode_reward", "crash_rate"), signals=stop,
    )


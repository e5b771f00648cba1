"""The DQN train loop: one function, read top to bottom (CleanRL style, TorchRL parts).

    collect a batch of frames (scenario-steps) with the epsilon-greedy policy
    -> write it to the prioritized replay buffer
    -> num_updates times: sample, loss (TD target from the soft-updated target network),
       Adam step with gradient clipping, priority update from td_error, soft target update
    -> anneal epsilon and the importance-sampling exponent beta, log, evaluate, checkpoint.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import time
from contextlib import ExitStack, contextmanager, nullcontext
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from torch.optim.swa_utils import AveragedModel
from torchrl._utils import timeit
from torchrl.objectives import SoftUpdate
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from uav_torchrl.objectives import get_loss_entry
from uav_torchrl.training import builders as B
from uav_torchrl.training.demonstrations import DEMO_KEY, DemoMixPolicy, demo_margin_term
from uav_torchrl.training.checkpoint import (
    FORMAT, collector_state, load_checkpoint, restore_collector_state, save_checkpoint,
)
from uav_torchrl.training.replay_io import FILENAME as REPLAY_FILE, load_replay_buffer, save_replay_buffer
from uav_torchrl.training.sweeps import sweep_name


# ------------------------------------------------------------------ config checks
def validate_config(cfg: DictConfig) -> None:
    """Every bad input raises a one-line ValueError before anything is written."""

    def positive_int(name: str, value: Any) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ValueError(f"{name}={value!r}: must be a positive integer")
        return value

    get_loss_entry(cfg.loss.name)
    env_config = B.make_env_config(cfg.env)  # UAVEnvConfig validates every field
    if env_config.action_mode != "discrete":
        raise ValueError(f"env.action_mode={env_config.action_mode!r}: the DQN losses need action_mode=discrete")
    c = cfg.collector
    num_envs = positive_int("collector.num_envs", c.num_envs)
    fpb = positive_int("collector.frames_per_batch", c.frames_per_batch)
    positive_int("collector.total_frames", c.total_frames)
    check_learning_starts(c.total_frames, c.learning_starts)
    if fpb % num_envs:
        raise ValueError(f"collector.frames_per_batch={fpb}: must be a multiple of collector.num_envs={num_envs}")
    num_workers = positive_int("collector.num_workers", c.get("num_workers", 1))
    if num_envs % num_workers:
        raise ValueError(f"collector.num_envs={num_envs}: must be a multiple of collector.num_workers={num_workers}")
    if not isinstance(cfg.get("compile", False), bool):
        raise ValueError(f"compile={cfg.get('compile')!r}: must be true or false")
    B.model_name(cfg.get("model"))
    n_steps = cfg.buffer.get("n_steps", 1)
    if not isinstance(n_steps, int) or isinstance(n_steps, bool) or n_steps < 1:
        raise ValueError(f"buffer.n_steps={n_steps!r}: must be an integer >= 1")
    if n_steps >= fpb // num_envs:
        raise ValueError(f"buffer.n_steps={n_steps}: must be < the steps per collected batch "
                         f"(collector.frames_per_batch / collector.num_envs = {fpb // num_envs})")
    positive_int("buffer.size", cfg.buffer.size)
    positive_int("buffer.batch_size", cfg.buffer.batch_size)
    if not isinstance(cfg.optim.num_updates, int) or cfg.optim.num_updates < 0:
        raise ValueError(f"optim.num_updates={cfg.optim.num_updates!r}: must be an integer >= 0")
    if cfg.logger.backend not in ("wandb", "csv", "none"):
        raise ValueError(f"unknown logger {cfg.logger.backend!r}; available: ['wandb', 'csv', 'none']")
    if cfg.optim.name not in ("adam", "sgd"):
        raise ValueError(f"unknown optimizer {cfg.optim.name!r}; available: ['adam', 'sgd']")
    if cfg.eval.get("weights", "online") not in ("online", "target", "swa"):
        raise ValueError(f"eval.weights={cfg.eval.get('weights')!r}: allowed values are online, target, swa")
    swa_start = cfg.eval.get("swa_start_fraction", 1 / 3)
    if not (isinstance(swa_start, (int, float)) and not isinstance(swa_start, bool) and 0 <= swa_start < 1):
        raise ValueError(f"eval.swa_start_fraction={swa_start!r}: must be a number in [0, 1)")
    lr_end = cfg.optim.get("lr_end")
    if lr_end is not None and not (isinstance(lr_end, (int, float)) and 0 <= lr_end):
        raise ValueError(f"optim.lr_end={lr_end!r}: must be null (constant learning rate) or a number >= 0")
    check_demo_config(cfg.get("demo") or {}, num_envs, num_workers)
    if cfg.device not in ("cpu", "cuda") and not str(cfg.device).startswith("cuda:"):
        raise ValueError(f"device={cfg.device!r}: allowed values are cpu, cuda, cuda:N")
    if str(cfg.device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={cfg.device!r}: CUDA is not available on this machine")


def check_demo_config(demo: Any, num_envs: int, num_workers: int) -> None:
    """demo.*: a known planner, a share that gives at least one scenario (and not all), one process."""
    from uav_torchrl.baselines import BASELINES

    if demo.get("policy") is None:
        return
    if demo.policy not in BASELINES or demo.policy == "drl_ec3":
        raise ValueError(f"demo.policy={demo.policy!r}: allowed values are null or one of "
                         f"{sorted(set(BASELINES) - {'drl_ec3'})}")
    share = demo.get("scenario_share", DEMO_DEFAULTS["scenario_share"])
    if not isinstance(share, (int, float)) or isinstance(share, bool) or not 1 <= demo_scenarios(share, num_envs) < num_envs:
        raise ValueError(f"demo.scenario_share={share!r}: must give at least 1 and fewer than "
                         f"collector.num_envs={num_envs} planner scenarios")
    for name in ("margin", "weight"):
        value = demo.get(name, DEMO_DEFAULTS[name])
        if not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0:
            raise ValueError(f"demo.{name}={value!r}: must be a number >= 0")
    if num_workers != 1:
        raise ValueError(f"demo.policy={demo.policy!r} needs collector.num_workers=1 (got {num_workers})")


DEMO_DEFAULTS = {"scenario_share": 0.25, "margin": 0.8, "weight": 1.0}  # configs/dqn_train.yaml's demo.*


def demo_scenarios(share: float, num_envs: int) -> int:
    """How many of the num_envs training scenarios the demo planner flies."""
    return int(round(float(share) * num_envs))


def check_learning_starts(total_frames: int, learning_starts: int) -> None:
    """A run whose budget ends before learning starts would make no gradient update: refused."""
    if total_frames <= learning_starts:
        raise ValueError(f"collector.total_frames={total_frames} <= collector.learning_starts={learning_starts}: "
                         "the run would make no gradient update; raise total_frames or lower learning_starts")


# Settings a resumed run may change (prefixes of dotted keys); every other setting is the saved run's.
RESUME_MAY_CHANGE = ("logger", "eval", "checkpoint", "collector.total_frames", "collector.max_train_time_s",
                     "num_threads", "resume")


def _dotted(tree: Any, prefix: str = "") -> dict[str, Any]:
    """{"a.b": leaf} of a nested dict (lists are leaves)."""
    if not isinstance(tree, dict):
        return {prefix: tree}
    out: dict[str, Any] = {}
    for k, v in tree.items():
        out.update(_dotted(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def _may_change(key: str) -> bool:
    return any(key == p or key.startswith(p + ".") for p in RESUME_MAY_CHANGE)


def check_resume_config(cfg: DictConfig, saved: dict, path: str) -> None:
    """One-line ValueError listing every setting that differs from the checkpoint's run config
    (except those in RESUME_MAY_CHANGE; a setting the checkpoint's code did not have yet is not compared)."""
    now, before = _dotted(OmegaConf.to_container(cfg, resolve=True)), _dotted(saved)
    keys = sorted(k for k in before if not _may_change(k) and now.get(k) != before[k])
    if keys:
        detail = "; ".join(f"{k}: checkpoint {before.get(k)!r} vs now {now.get(k)!r}" for k in keys)
        raise ValueError(f"cannot resume from {path!r}: incompatible config ({detail}); "
                         f"only {', '.join(RESUME_MAY_CHANGE[:-1])} may change")


def resume_config(cfg: DictConfig, overrides: list[str]) -> DictConfig:
    """The run config for ``resume=PATH``: the checkpoint's saved config, with the command-line
    ``overrides`` (Hydra's override strings, e.g. ``logger=csv``) of the settings that may change
    taken from ``cfg`` (the config Hydra composed). An override of any other setting must leave it
    as saved, else a one-line ValueError lists every differing key."""
    path = str(cfg.resume)
    saved = OmegaConf.create(load_checkpoint(path)["cfg"])
    with open_dict(cfg):  # settings newer than the checkpoint keep their composed (default) values
        saved = OmegaConf.merge(cfg, saved)
    with open_dict(saved):
        saved.resume = path
        for override in overrides:
            key = override.lstrip("~+").split("=", 1)[0]
            if key.startswith("hydra.") or key == "hydra" or not _may_change(key):
                continue
            OmegaConf.update(saved, key, OmegaConf.select(cfg, key), merge=False, force_add=True)
    given = {o.lstrip("~+").split("=", 1)[0] for o in overrides}
    fixed = [k for k in given if not k.startswith("hydra") and not _may_change(k)]
    now = _dotted(OmegaConf.to_container(cfg, resolve=True))
    before = _dotted(OmegaConf.to_container(saved, resolve=True))
    keys = sorted(k for k in set(now) | set(before)
                  if any(k == f or k.startswith(f + ".") for f in fixed) and now.get(k) != before.get(k))
    if keys:
        detail = "; ".join(f"{k}: checkpoint {before.get(k)!r} vs now {now.get(k)!r}" for k in keys)
        raise ValueError(f"cannot resume from {path!r}: the run's settings cannot change ({detail}); "
                         f"only {', '.join(RESUME_MAY_CHANGE[:-1])} may")
    return saved


# ------------------------------------------------------------------ signals
class RunInterrupted(Exception):
    """A SIGINT / SIGTERM during the final evaluation (the checkpoint already holds the whole run)."""


class StopSignals:
    """SIGINT and SIGTERM handlers for a training run (installed in the main thread; elsewhere a no-op).

    While training, a signal sets ``requested``: the loop finishes its batch, checkpoints and stops.
    Inside ``finish_run`` (the final evaluation) a signal raises ``RunInterrupted`` at once.
    ``restore()`` puts the previous handlers back.
    """

    def __init__(self) -> None:
        self.requested, self.name, self._raise = False, None, False
        self._previous: dict = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass

    def _handle(self, signum, _frame) -> None:
        self.requested, self.name = True, signal.Signals(signum).name
        if self._raise:
            self._raise = False
            raise RunInterrupted(self.name)

    def raise_on_signal(self, on: bool) -> None:
        if on and self.requested:
            raise RunInterrupted(self.name)
        self._raise = on

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}


def interrupted_in_final_evaluation(stop: StopSignals, run_dir: str, frames: int) -> dict:
    """The one-line message and the return value of a run stopped during its final evaluation."""
    tqdm.write(f"{stop.name} during the final evaluation: {run_dir}/checkpoint.pt holds all {frames} frames; "
               f"no metrics.json written (evaluate with resume={run_dir})")
    return {"interrupted": True, "frames": frames, "stage": "final_evaluation"}


def library_logs_through(bar) -> ExitStack:
    """TorchRL's INFO lines (e.g. "Initialized LazyTensorStorage") go through ``tqdm.write`` while the
    progress bar is shown, so they do not break it; close the returned stack with the bar."""
    stack = ExitStack()
    if not bar.disable:
        stack.enter_context(logging_redirect_tqdm(loggers=[logging.getLogger("torchrl")]))
    return stack


# ------------------------------------------------------------------ evaluation
def greedy_evaluation(actor, config, seeds, device) -> dict:
    """evaluate_policy on held-out seeds, without touching the training RNG streams."""
    from uav_torchrl.evaluation import evaluate_policy

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # single-scenario episodes: tensors too small to gain from threads
    try:
        with torch.random.fork_rng(devices=[]), torch.no_grad():
            return evaluate_policy(actor, config, list(seeds), device=device)
    finally:
        torch.set_num_threads(threads)


def _plot_learning_curve(history: dict, path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    if history["train"]:
        ax.plot([h["frames"] for h in history["train"]], [h["coverage_score"] for h in history["train"]],
                label="training episodes (epsilon-greedy)", alpha=0.7)
    if history["eval"]:
        ax.plot([h["frames"] for h in history["eval"]], [h["coverage_score"] for h in history["eval"]],
                "o-", label="greedy, held-out seeds")
    ax.set_xlabel("frames (scenario-steps)")
    ax.set_ylabel("coverage score (mean F_m / T)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _versions() -> dict[str, str]:
    import importlib.metadata as md
    import platform

    out = {"python": platform.python_version()}
    for name in ("torch", "torchrl", "tensordict", "uav_torchrl", "hydra-core", "wandb"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            pass
    return out


# ------------------------------------------------------------------ the loop
def train(cfg: DictConfig, run_dir: str, *, stop_after_batches: int | None = None, progress: bool = True) -> dict:
    """Train, evaluate and write config.yaml, checkpoint.pt, metrics.json, learning_curve.png.

    stop_after_batches: stop as if interrupted (SIGINT) after that many batches of this call
    (used by the resume test). Returns the metrics dict (``{"interrupted": True, ...}`` if stopped).
    """
    validate_config(cfg)
    resume = load_checkpoint(cfg.resume) if cfg.get("resume") else None
    if resume is not None:
        check_resume_config(cfg, resume["cfg"], cfg.resume)
        if cfg.collector.total_frames < resume["frames"]:
            raise ValueError(f"collector.total_frames={cfg.collector.total_frames}: the checkpoint {cfg.resume!r} "
                             f"is already at {resume['frames']} frames")
    if cfg.logger.get("group") is None and (group := sweep_name()) is not None:
        with open_dict(cfg):  # every run of a Hydra sweep in one W&B group: the sweep's name
            cfg.logger.group = group
    torch.set_num_threads(int(cfg.num_threads))  # the env and the network share these threads
    torch.manual_seed(cfg.seed)
    device = cfg.device
    os.makedirs(run_dir, exist_ok=True)
    OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"), resolve=True)

    # ---- hyperparameters, all visible here
    total_frames = cfg.collector.total_frames
    frames_per_batch = cfg.collector.frames_per_batch
    num_envs = cfg.collector.num_envs
    num_workers = int(cfg.collector.get("num_workers", 1))  # >1: MultiSyncCollector, one env per worker
    learning_starts = cfg.collector.learning_starts
    batch_size, num_updates = cfg.buffer.batch_size, cfg.optim.num_updates
    beta_init, beta_end = cfg.buffer.beta_init, cfg.buffer.beta_end
    anneal_frames = int(cfg.exploration.annealing_fraction * total_frames)
    max_grad_norm = cfg.optim.max_grad_norm
    loss_name = cfg.loss.name

    # ---- env, network, policy, collector, buffer, loss, target updater, optimizer, logger
    env_config = B.make_env_config(cfg.env)
    env_kwargs = {  # training-only env transforms: potential shaping, start curriculum (envs/shaping.py)
        "shaping_weight": float(cfg.get("shaping", {}).get("weight", 0.0)), "gamma": float(cfg.loss.gamma),
        "move_cost": float(cfg.get("shaping", {}).get("move_cost", 0.0)),
        "shaping_target": str(cfg.get("shaping", {}).get("target", "never_covered")),
        "time_limit": str(cfg.get("time_limit", "truncated")),
        "random_start_fraction": float(cfg.get("curriculum", {}).get("random_start_fraction", 0.0)),
        "fixed_plans": tuple(cfg.get("curriculum", {}).get("fixed_plans", ()) or ()),
        "fixed_plan_share": float(cfg.get("curriculum", {}).get("fixed_plan_share", 0.0)),
    }
    env = B.make_env(env_config, num_envs, device=device, seed=cfg.seed, **env_kwargs)
    action_spec = env.base_env.full_action_spec_unbatched
    dueling = get_loss_entry(loss_name).dueling
    model_cfg = OmegaConf.to_container(cfg.model, resolve=True)
    qnet = B.make_qnet(env_config, dueling=dueling, head_hidden=model_cfg.get("head_hidden", 128), model=model_cfg,
                       observation_spec=env.observation_spec).to(device)
    actor = B.make_actor(env_config, qnet, action_spec, model=model_cfg)  # masked: legal moves only
    policy, egreedy = B.make_exploration(
        actor, action_spec["agents", "action"], cfg.exploration.eps_init, cfg.exploration.eps_end, anneal_frames,
        mask_key=B.action_mask_key(model_cfg),
    )
    egreedy = egreedy.to(device)
    # demo.policy: the first demo.scenario_share of the scenarios fly a planner (training/demonstrations.py)
    demo_cfg = cfg.get("demo") or {}
    demo = {**DEMO_DEFAULTS, **{k: v for k, v in demo_cfg.items() if k in DEMO_DEFAULTS}}
    num_demo = demo_scenarios(demo["scenario_share"], num_envs) if demo_cfg.get("policy") else 0
    if num_demo:
        from uav_torchrl.baselines import make_baseline

        planner = make_baseline(demo_cfg.policy, env.base_env)
        planner.set_seed(cfg.seed)
        policy = DemoMixPolicy(policy, planner, num_demo)
    env_fns = None
    if num_workers > 1:  # the main env above only provides specs and the loss's action spec
        env_fns = B.worker_env_fns(env_config, num_envs, num_workers, device=device, seed=cfg.seed, env_kwargs=env_kwargs)
    collector = B.make_collector(
        env, policy, frames_per_batch, total_frames, device=device, num_workers=num_workers, env_fns=env_fns
    )
    buffer_dir = os.path.join(run_dir, "replay_buffer")
    views, rebuilt, state = B.view_transform(env)  # observation=local: views rebuilt on sample
    rb = B.make_buffer(
        cfg.buffer.size, batch_size, cfg.buffer.alpha, beta_init, cfg.buffer.on_disk,
        os.path.join(run_dir, "replay_scratch") if cfg.buffer.on_disk else None, seed=cfg.seed,
        device="cpu" if cfg.buffer.on_disk else device,
        # n-step returns (MultiStepTransform), [B, T] -> [B * T] items, views dropped on write
        transform=B.make_replay_transform(int(cfg.buffer.get("n_steps", 1)), cfg.loss.gamma, views),
    )
    buffer_keys = B.buffer_keys(actor, rebuilt, state)  # views left out, their compact state kept
    if num_demo:
        buffer_keys.append(DEMO_KEY)  # [N] bool: the frame was flown by the planner
    loss = B.make_loss(loss_name, actor, env, cfg.loss).to(device)
    target_updater = SoftUpdate(loss, tau=cfg.loss.tau)
    optim_kwargs = {k: v for k, v in cfg.optim.items() if k not in ("name", "lr", "lr_end", "max_grad_norm", "num_updates")}
    optimizer = B.make_optimizer(cfg.optim.name, loss.parameters(), cfg.optim.lr, **optim_kwargs)
    eval_seeds = [cfg.eval.seed_offset + i for i in range(cfg.eval.num_seeds)]
    # evaluation env: the training env with eval.env's overrides (e.g. the paper preset's take-off
    # above the base stations when training starts are randomised)
    eval_config = env_config.replace(**dict(cfg.eval.get("env") or {}))

    # one gradient step: loss (writes td_error), backward, clip, optimizer step; compile=true: torch.compile
    # demo.policy: plus demo.weight x DQfD's large-margin term on the planner's frames
    demo_term = None
    if num_demo and demo["weight"] > 0:
        def demo_term(sample):
            return float(demo["weight"]) * demo_margin_term(actor, sample, float(demo["margin"]))
    update = B.make_update(loss, optimizer, max_grad_norm, compile=bool(cfg.get("compile", False)),
                           extra_loss=demo_term)

    frames, updates, batches, elapsed_before = 0, 0, 0, 0.0
    history: dict[str, list] = {"train": [], "eval": []}
    if resume is not None:  # continue exactly where the checkpoint stopped
        qnet.load_state_dict(resume["model"])
        loss.load_state_dict(resume["loss"])
        optimizer.load_state_dict(resume["optimizer"])
        egreedy.load_state_dict(resume["egreedy"])
        if num_workers == 1 and resume.get("collector_state"):  # exact resume; workers restart their envs instead
            restore_collector_state(collector, env, resume["collector_state"])
        if num_demo and resume.get("demo_planner"):
            policy.load_planner_state(resume["demo_planner"])
        torch.set_rng_state(resume["rng"]["torch"])
        rb._rng.set_state(resume["rng"]["buffer"])
        if resume.get("buffer_dir") and os.path.isdir(resume["buffer_dir"]):
            rb.loads(resume["buffer_dir"])
        elif resume.get("buffer_file"):  # the compact in-memory buffer file of replay_io
            ckpt_dir = cfg.resume if os.path.isdir(cfg.resume) else os.path.dirname(os.path.abspath(cfg.resume))
            load_replay_buffer(rb, os.path.join(ckpt_dir, resume["buffer_file"]), resume["frames"])
        frames, updates, batches = resume["frames"], resume["updates"], resume["batches"]
        elapsed_before, history = resume["elapsed_s"], resume["history"]
    keep_best = bool(cfg.eval.get("keep_best", False))
    eval_weights = cfg.eval.get("weights", "online")
    best = resume.get("best") if resume else None
    # eval.weights=swa: the equal-weight mean of the online weights after each batch from
    # eval.swa_start_fraction of the run on (torch.optim.swa_utils.AveragedModel)
    swa = AveragedModel(qnet) if eval_weights == "swa" else None
    swa_start_frames = float(cfg.eval.get("swa_start_fraction", 1 / 3)) * total_frames
    if swa is not None and resume is not None and resume.get("swa") is not None:
        swa.load_state_dict(resume["swa"])

    logger = B.make_logger(
        cfg.logger.backend, run_dir, cfg.logger.exp_name, mode=cfg.logger.get("mode", "offline"),
        project=cfg.logger.get("project"), group=cfg.logger.get("group"),
        config=OmegaConf.to_container(cfg, resolve=True),
    )

    # what a checkpoint says about the run (best_policy.pt carries it too)
    record = {"format": FORMAT, "env_config": env_config.to_dict(), "cfg": OmegaConf.to_container(cfg, resolve=True),
              "model_cfg": B.model_record(model_cfg, dueling, env.observation_spec)}

    def checkpoint() -> None:
        """The full run state, the replay buffer included: memmap dumps (buffer.on_disk=true) or the
        compact replay_buffer.pt of replay_io, written before checkpoint.pt (which names its frames)."""
        with timeit("checkpoint"):
            buffer_saved, buffer_file = None, None
            if cfg.buffer.on_disk and len(rb):
                rb.dumps(buffer_dir)
                buffer_saved = buffer_dir
            elif not cfg.buffer.on_disk:
                save_replay_buffer(rb, os.path.join(run_dir, REPLAY_FILE), frames)
                buffer_file = REPLAY_FILE
            single = num_workers == 1
            save_checkpoint(
                {
                    **record,
                    "frames": frames, "updates": updates, "batches": batches,
                    "elapsed_s": elapsed_before + (time.perf_counter() - start),
                    "model": qnet.state_dict(),
                    "loss": loss.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "egreedy": egreedy.state_dict(),
                    # the env and collector state of a single process (workers' envs are not saved)
                    "collector_state": collector_state(collector, env) if single else {},
                    "rng": {"torch": torch.get_rng_state(), "buffer": rb._rng.get_state()},
                    "buffer_dir": buffer_saved,
                    "buffer_file": buffer_file,
                    "history": history,
                    "best": best,
                    "swa": swa.state_dict() if swa is not None else None,
                    "demo_planner": policy.planner_state() if num_demo else None,
                },
                os.path.join(run_dir, "checkpoint.pt"),
            )

    # SIGINT / SIGTERM: finish the current batch, write a checkpoint, stop (during the final evaluation: stop there).
    stop = StopSignals()

    start = time.perf_counter()
    next_eval = (frames // cfg.eval.every_frames + 1) * cfg.eval.every_frames
    next_ckpt = (frames // cfg.checkpoint.every_frames + 1) * cfg.checkpoint.every_frames
    total_frames = collector.total_frames  # rounded up to a multiple of frames_per_batch
    bar = tqdm(total=total_frames, initial=frames, unit="frame", dynamic_ncols=True, disable=not progress)
    quiet_bar = library_logs_through(bar)
    batches_this_call = 0
    timeit.erase()
    collect_iter = iter(collector)
    try:
        while frames < total_frames:
            with timeit("collect"):
                data = next(collect_iter)  # [num_envs, frames_per_batch / num_envs]
            n = data.numel()
            frames += n
            batches += 1
            batches_this_call += 1

            with timeit("buffer_extend"):
                rb.extend(data.select(*buffer_keys, strict=False))  # [num_envs, T]: the buffer transform flattens it

            # ---- learning
            losses = []
            if frames >= learning_starts and num_updates > 0:
                for group in optimizer.param_groups:  # optim.lr_end: linear decay over the run's frames
                    group["lr"] = learning_rate(frames, total_frames, cfg.optim.lr, cfg.optim.get("lr_end"))
                for _ in range(num_updates):
                    with timeit("sample"):
                        sample = rb.sample().to(device)
                    with timeit("update"):
                        loss_value, grad_norm = update(sample)
                        target_updater.step()
                    with timeit("priority"):
                        rb.update_tensordict_priority(sample)
                    updates += 1
                    losses.append(loss_value)

            if swa is not None and losses and frames >= swa_start_frames:
                swa.update_parameters(qnet)

            # ---- schedules: epsilon per frame, beta linearly in frames
            egreedy.step(n)
            rb.sampler.beta = beta_init + (beta_end - beta_init) * min(1.0, frames / total_frames)
            if num_workers > 1:  # the workers act with the new weights and epsilon from the next batch on
                with timeit("weight_sync"):
                    collector.update_policy_weights_()

            # ---- metrics of this batch
            with timeit("log"):
                nxt = data[num_demo:]["next"]  # the navigator's own scenarios (not the demo planner's)
                done = nxt["done"].squeeze(-1)
                metrics = {
                    "train/reward_per_step": nxt["reward"].mean().item(),
                    "train/coverage": nxt["coverage"].mean().item(),
                    "train/mean_sinr_db": nxt["agents", "sinr_db"].mean().item(),
                    "train/crash_rate": nxt["agents", "crashed"].float().mean().item(),
                    "train/epsilon": egreedy.eps.item(),
                    "train/lr": optimizer.param_groups[0]["lr"],
                    "train/beta": rb.sampler.beta,
                    "train/updates": updates,
                }
                if done.any():
                    metrics["train/episode_reward"] = nxt["episode_reward"][done].mean().item()
                    metrics["train/episode_coverage_score"] = nxt["coverage_score"][done].mean().item()
                    metrics["train/episode_fairness"] = nxt["fairness"][done].mean().item()
                    history["train"].append({"frames": frames, "coverage_score": metrics["train/episode_coverage_score"],
                                             "episode_reward": metrics["train/episode_reward"]})
                if losses:
                    metrics["train/loss"] = torch.stack(losses).mean().item()
                    metrics["train/grad_norm"] = float(grad_norm)
                elapsed = time.perf_counter() - start
                metrics["train/frames_per_s"] = (frames - (resume["frames"] if resume else 0)) / max(elapsed, 1e-9)
                if frames >= next_eval or frames >= total_frames:
                    with evaluated_weights(loss, actor, eval_weights, qnet, swa):  # target / swa: those weights
                        periodic_evaluation(actor, eval_config, eval_seeds, device, frames, metrics, history)
                        if keep_best or eval_weights != "online":  # the best one, or the latest one
                            best = track_best(best if keep_best else None, frames, metrics["eval/coverage_score"],
                                              qnet.state_dict())
                    next_eval += cfg.eval.every_frames
                if logger is not None:
                    for k, v in {**metrics, **timeit.todict(prefix="time")}.items():
                        logger.log_scalar(k, v, step=frames)
                bar.update(n)
                postfix = {"fps": f"{metrics['train/frames_per_s']:.0f}", "eps": f"{metrics['train/epsilon']:.2f}",
                           "cov": f"{metrics['train/coverage']:.3f}"}
                if "train/episode_reward" in metrics:
                    postfix["R"] = f"{metrics['train/episode_reward']:.3g}"
                if "eval/coverage_score" in metrics:
                    postfix["eval_cov"] = f"{metrics['eval/coverage_score']:.3f}"
                bar.set_postfix(postfix)

            interrupted = stop.requested or (stop_after_batches is not None and batches_this_call >= stop_after_batches)
            if frames >= next_ckpt or interrupted:
                checkpoint()
                next_ckpt = (frames // cfg.checkpoint.every_frames + 1) * cfg.checkpoint.every_frames
            if interrupted:
                bar.close()
                tqdm.write(f"{stop.name or 'stopped'} at {frames} of {total_frames} frames: checkpoint written to "
                           f"{run_dir}/checkpoint.pt (continue with resume={run_dir})")
                collector.shutdown()
                stop.restore()
                return {"interrupted": True, "frames": frames}
        train_time_s = elapsed_before + (time.perf_counter() - start)
        checkpoint()
        collector.shutdown()
    except BaseException:
        stop.restore()
        raise
    finally:
        bar.close()
        quiet_bar.close()

    # ---- final greedy evaluation on held-out seeds (the paper's test examples), of the kept policy
    run_info = {"frames": frames, "updates": updates, "train_time_s": train_time_s, "loss": loss_name,
                "buffer_bytes_per_frame": buffer_bytes_per_frame(rb)}
    if best is not None:  # eval.keep_best or eval.weights=target / swa: the evaluated weights are the run's policy
        run_info["selected"] = {**select_best(best, qnet, record, "model", run_dir), "weights": eval_weights}
    return finish_run(
        actor, eval_config, cfg, device, run_dir, logger, history,
        run_info=run_info,
        title=f"{loss_name}, {env_config.observation} observation, K={env_config.num_uavs}",
        logged=("coverage_score", "fairness", "mean_sinr_db", "episode_reward", "crash_rate"),
        signals=stop,
    )


def learning_rate(frames: int, total_frames: int, lr: float, lr_end: float | None) -> float:
    """The learning rate after ``frames`` frames: ``lr`` throughout when ``lr_end`` is None, else
    linear from ``lr`` at frame 0 to ``lr_end`` at ``total_frames`` (a function of the frame count,
    so a resumed run continues the same schedule)."""
    if lr_end is None:
        return float(lr)
    return float(lr) + (float(lr_end) - float(lr)) * min(1.0, frames / max(total_frames, 1))


def buffer_bytes_per_frame(rb) -> float:
    """Bytes the replay storage holds per item (one scenario-step), from its allocated tensors."""
    storage = getattr(rb.storage, "_storage", None)
    if storage is None or not hasattr(storage, "items"):
        return float("nan")
    total = sum(v.nbytes for v in storage.values(True, True) if isinstance(v, torch.Tensor))
    return total / max(rb.storage.max_size, 1)


def periodic_evaluation(actor, env_config, eval_seeds, device, frames, metrics, history) -> None:
    """Greedy evaluation during training: adds eval/<metric> to ``metrics`` and a row to history["eval"]."""
    with timeit("eval"):
        result = greedy_evaluation(actor, env_config, eval_seeds, device)
    for k, v in result["mean"].items():
        metrics[f"eval/{k}"] = v
    history["eval"].append({"frames": frames, **result["mean"]})


BEST_FILE = "best_policy.pt"


def evaluated_weights(loss, actor, weights: str, qnet=None, swa=None):
    """The weights a greedy evaluation uses: the online network's ("online": as they are), for
    "target" the soft-updated target network's (a Polyak average of the online weights over the
    last ~1 / tau updates), for "swa" the equal-weight mean in ``swa`` (an ``AveragedModel`` of
    ``qnet``; the online weights until it holds one), swapped in for the ``with`` block."""
    if weights == "target":
        return loss.target_value_network_params.to_module(actor)
    if weights == "swa" and swa is not None and int(swa.n_averaged) > 0:
        return swapped_state(qnet, swa.module.state_dict())
    return nullcontext()


@contextmanager
def swapped_state(module: torch.nn.Module, state: dict):
    """``module`` holds ``state`` inside the ``with`` block and its own weights again after it."""
    own = {k: v.detach().clone() for k, v in module.state_dict().items()}
    module.load_state_dict(state)
    try:
        yield
    finally:
        module.load_state_dict(own)


def track_best(best: dict | None, frames: int, score: float, weights: dict) -> dict:
    """eval.keep_best: the weights of the best periodic greedy evaluation so far (a tie keeps the earlier)."""
    if best is not None and score <= best["coverage_score"]:
        return best
    return {"frames": int(frames), "coverage_score": float(score),
            "weights": {k: v.detach().clone() for k, v in weights.items()}}


def select_best(best: dict, module: torch.nn.Module, record: dict, weights_key: str, run_dir: str) -> dict:
    """Loads the kept weights into ``module`` (for the final evaluation) and writes them with ``record``
    (the checkpoint's config fields) to run_dir/best_policy.pt, which ``load_policy`` reads like a
    checkpoint; returns metrics.json's "selected" entry. checkpoint.pt keeps the last state (resume)."""
    module.load_state_dict(best["weights"])
    save_checkpoint({**record, weights_key: best["weights"], "frames": best["frames"]}, os.path.join(run_dir, BEST_FILE))
    return {"file": BEST_FILE, "frames": best["frames"], "validation_coverage_score": best["coverage_score"]}


def finish_run(actor, env_config, cfg, device, run_dir, logger, history, run_info, title, logged,
               signals: StopSignals) -> dict:
    """Final greedy evaluation on cfg.eval's held-out seeds; writes metrics.json (atomically) and
    learning_curve.png, logs ``logged`` metrics and closes W&B. Shared by the DQN and DDPG loops.
    A SIGINT / SIGTERM during the evaluation stops it with the one-line message of
    ``interrupted_in_final_evaluation`` (nothing written); ``signals``' old handlers are restored
    either way."""
    try:
        return _final_evaluation(actor, env_config, cfg, device, run_dir, logger, history, run_info, title, logged,
                                 signals)
    except RunInterrupted:
        return interrupted_in_final_evaluation(signals, run_dir, run_info["frames"])
    finally:
        signals.restore()


def _final_evaluation(actor, env_config, cfg, device, run_dir, logger, history, run_info, title, logged,
                      signals: StopSignals) -> dict:
    final_seeds = [cfg.eval.final_seed_offset + i for i in range(cfg.eval.final_episodes)]
    signals.raise_on_signal(True)
    try:
        result = greedy_evaluation(actor, env_config, final_seeds, device)
    finally:
        signals.raise_on_signal(False)
    out = {
        **result["mean"],
        "summary": result["summary"],
        "eval_seeds": final_seeds,
        **run_info,
        "frames_per_s": run_info["frames"] / max(run_info["train_time_s"], 1e-9),
        "observation": env_config.observation,
        "reward": env_config.reward,
        "seed": cfg.seed,
        "versions": _versions(),
        "timers": timeit.todict(percall=False),
    }
    tmp = os.path.join(run_dir, "metrics.json.tmp")
    with open(tmp, "w") as fh:
        json.dump(out, fh, indent=2, default=float)
    os.replace(tmp, os.path.join(run_dir, "metrics.json"))
    _plot_learning_curve(history, os.path.join(run_dir, "learning_curve.png"), title)
    if logger is not None:
        for k in logged:
            logger.log_scalar(f"final/{k}", result["mean"][k], step=run_info["frames"])
        if hasattr(logger, "experiment") and cfg.logger.backend == "wandb":
            logger.experiment.finish()
    return out

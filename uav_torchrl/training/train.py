"""``train(cfg, run_dir)``: the entry point of recipes/dqn_train.py, and the DQN loop in its phases.

``train`` runs the loop of the loss family (``objectives.LossEntry.loop``: a name registered with
``register_loop`` or an import path "pkg.module:function"). The DQN loop, phase by phase:

    set-up (phases.start_run)  -> build_dqn: env, Q-network, epsilon-greedy policy, collector,
                                  prioritized replay buffer, loss, target updater, optimizer
    collect                    -> a batch of frames (scenario-steps), written to the replay buffer
    update                     -> optim.num_updates times: sample, loss (TD target from the target
                                  network), Adam step with clipping, priorities from td_error, soft target update
    schedules, batch_metrics   -> anneal epsilon and beta; log
    validate and select        -> phases.validate_and_select (greedy, validation seeds, keep-best)
    checkpoint                 -> dqn_checkpoint (and restore_dqn on resume=)
    final evaluation           -> phases.finish_run
"""

from __future__ import annotations

import importlib
import os
import time
from dataclasses import dataclass
from typing import Any, Callable

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl._utils import timeit
from torchrl.objectives import SoftUpdate

from uav_torchrl.objectives import get_loss_entry
from uav_torchrl.training import builders as B
from uav_torchrl.training.checkpoint import collector_state, restore_collector_state
from uav_torchrl.training.phases import (
    RunCounters, StopSignals, checkpoint_dir, finish_run, log_metrics, make_run_logger, next_multiple, positive_int,
    progress_bar, run_record, select_best, start_run, stopped_in_training, validate_and_select, validate_common,
    write_checkpoint,
)
from uav_torchrl.training.replay_io import FILENAME as REPLAY_FILE, load_replay_buffer, save_replay_buffer

__all__ = ["train", "register_loop", "training_loop", "train_dqn", "validate_config"]


# ------------------------------------------------------------------ the entry point
TRAIN_LOOPS: dict[str, Callable[..., dict]] = {}


def register_loop(name: str, loop: Callable[..., dict]) -> None:
    """``loop(cfg, run_dir, *, stop_after_batches=None, progress=True) -> metrics dict`` for losses
    whose ``LossEntry.loop`` is ``name``."""
    TRAIN_LOOPS[name] = loop


def training_loop(name: str) -> Callable[..., dict]:
    """The registered loop ``name``, or the function at an import path "pkg.module:function"."""
    if name in TRAIN_LOOPS:
        return TRAIN_LOOPS[name]
    if ":" in name:
        module, _, attr = name.partition(":")
        return getattr(importlib.import_module(module), attr)
    raise ValueError(f"unknown training loop {name!r}; available: {sorted(TRAIN_LOOPS)} or an import path pkg.mod:fn")


def train(cfg: DictConfig, run_dir: str, *, stop_after_batches: int | None = None, progress: bool = True) -> dict:
    """Train, evaluate and write config.yaml, versions.json, checkpoint.pt, metrics.json, learning_curve.png.

    stop_after_batches: stop as if interrupted after that many batches of this call (the resume
    tests). Returns the metrics dict ({"interrupted": True, "frames": ..., "signal": ...} if stopped).
    """
    loop = training_loop(get_loss_entry(cfg.loss.name).loop)
    return loop(cfg, run_dir, stop_after_batches=stop_after_batches, progress=progress)


# ------------------------------------------------------------------ set-up: config checks
def validate_config(cfg: DictConfig) -> None:
    """The common checks (phases.validate_common), then the DQN family's: one-line ValueErrors."""
    validate_common(cfg)
    get_loss_entry(cfg.loss.name)
    env_config = B.make_env_config(cfg.env)
    if env_config.action_mode != "discrete":
        raise ValueError(f"env.action_mode={env_config.action_mode!r}: the DQN losses need action_mode=discrete")
    c = cfg.collector
    num_workers = positive_int("collector.num_workers", c.get("num_workers", 1))
    if c.num_envs % num_workers:
        raise ValueError(f"collector.num_envs={c.num_envs}: must be a multiple of collector.num_workers={num_workers}")
    if not isinstance(cfg.get("compile", False), bool):
        raise ValueError(f"compile={cfg.get('compile')!r}: must be true or false")
    B.model_name(cfg.get("model"))
    n_steps = cfg.buffer.get("n_steps", 1)
    if not isinstance(n_steps, int) or isinstance(n_steps, bool) or n_steps < 1:
        raise ValueError(f"buffer.n_steps={n_steps!r}: must be an integer >= 1")
    if n_steps >= c.frames_per_batch // c.num_envs:
        raise ValueError(f"buffer.n_steps={n_steps}: must be < the steps per collected batch "
                         f"(collector.frames_per_batch / collector.num_envs = {c.frames_per_batch // c.num_envs})")
    positive_int("buffer.size", cfg.buffer.size)
    positive_int("buffer.batch_size", cfg.buffer.batch_size)
    if not isinstance(cfg.optim.num_updates, int) or cfg.optim.num_updates < 0:
        raise ValueError(f"optim.num_updates={cfg.optim.num_updates!r}: must be an integer >= 0")
    if cfg.optim.name not in ("adam", "sgd"):
        raise ValueError(f"unknown optimizer {cfg.optim.name!r}; available: ['adam', 'sgd']")
    lr_end = cfg.optim.get("lr_end")
    if lr_end is not None and not (isinstance(lr_end, (int, float)) and 0 <= lr_end):
        raise ValueError(f"optim.lr_end={lr_end!r}: must be null (constant learning rate) or a number >= 0")


# ------------------------------------------------------------------ set-up: the DQN's parts
@dataclass
class DQNParts:
    """Everything build_dqn makes (TorchRL parts), passed to the phases below."""

    env_config: Any
    eval_config: Any
    env: Any
    qnet: torch.nn.Module
    actor: Any
    egreedy: Any
    collector: Any
    rb: Any
    buffer_keys: list
    loss: Any
    target_updater: SoftUpdate
    optimizer: torch.optim.Optimizer
    update: Callable
    model_record: dict


def env_options(cfg: DictConfig) -> dict[str, Any]:
    """make_env's training-only transforms (envs/shaping.py): potential shaping, start curriculum, plan mix."""
    shaping, curriculum = cfg.get("shaping", {}), cfg.get("curriculum", {})
    return {
        "shaping_weight": float(shaping.get("weight", 0.0)), "gamma": float(cfg.loss.gamma),
        "random_start_fraction": float(curriculum.get("random_start_fraction", 0.0)),
        "fixed_plans": tuple(curriculum.get("fixed_plans", ()) or ()),
        "fixed_plan_share": float(curriculum.get("fixed_plan_share", 0.0)),
    }


def build_dqn(cfg: DictConfig, run_dir: str) -> DQNParts:
    """The env, Q-network, epsilon-greedy policy, collector, replay buffer, loss and optimizer of cfg."""
    c, device = cfg.collector, cfg.device
    num_workers = int(c.get("num_workers", 1))  # > 1: MultiSyncCollector, one env per worker
    env_config, kwargs = B.make_env_config(cfg.env), env_options(cfg)
    env = B.make_env(env_config, c.num_envs, device=device, seed=cfg.seed, **kwargs)
    action_spec = env.base_env.full_action_spec_unbatched
    dueling = get_loss_entry(cfg.loss.name).dueling
    model_cfg = OmegaConf.to_container(cfg.model, resolve=True)
    qnet = B.make_qnet(env_config, dueling=dueling, head_hidden=model_cfg.get("head_hidden", 128), model=model_cfg,
                       observation_spec=env.observation_spec).to(device)
    actor = B.make_actor(env_config, qnet, action_spec, model=model_cfg)  # masked: legal moves only
    policy, egreedy = B.make_exploration(
        actor, action_spec["agents", "action"], cfg.exploration.eps_init, cfg.exploration.eps_end,
        int(cfg.exploration.annealing_fraction * c.total_frames), mask_key=B.action_mask_key(model_cfg))
    env_fns = None
    if num_workers > 1:  # the main env above only provides specs and the loss's action spec
        env_fns = B.worker_env_fns(env_config, c.num_envs, num_workers, device=device, seed=cfg.seed, env_kwargs=kwargs)
    collector = B.make_collector(env, policy, c.frames_per_batch, c.total_frames, device=device,
                                 num_workers=num_workers, env_fns=env_fns)
    views, rebuilt, state = B.view_transform(env)  # observation=local: views rebuilt on sample
    rb = B.make_buffer(
        cfg.buffer.size, cfg.buffer.batch_size, cfg.buffer.alpha, cfg.buffer.beta_init, cfg.buffer.on_disk,
        os.path.join(run_dir, "replay_scratch") if cfg.buffer.on_disk else None, seed=cfg.seed,
        device="cpu" if cfg.buffer.on_disk else device,
        # n-step returns (MultiStepTransform), [B, T] -> [B * T] items, views dropped on write
        transform=B.make_replay_transform(int(cfg.buffer.get("n_steps", 1)), cfg.loss.gamma, views),
    )
    loss = B.make_loss(cfg.loss.name, actor, env, cfg.loss).to(device)
    optim_kwargs = {k: v for k, v in cfg.optim.items() if k not in ("name", "lr", "lr_end", "max_grad_norm", "num_updates")}
    optimizer = B.make_optimizer(cfg.optim.name, loss.parameters(), cfg.optim.lr, **optim_kwargs)
    return DQNParts(
        env_config=env_config,
        # evaluation env: the training env with eval.env's overrides (e.g. the paper preset's take-off)
        eval_config=env_config.replace(**dict(cfg.eval.get("env") or {})),
        env=env, qnet=qnet, actor=actor, egreedy=egreedy.to(device), collector=collector, rb=rb,
        buffer_keys=B.buffer_keys(actor, rebuilt, state),  # views left out, their compact state kept
        loss=loss, target_updater=SoftUpdate(loss, tau=cfg.loss.tau), optimizer=optimizer,
        # one gradient step: loss (writes td_error), backward, clip, optimizer step; compile=true: torch.compile
        update=B.make_update(loss, optimizer, cfg.optim.max_grad_norm, compile=bool(cfg.get("compile", False))),
        model_record=B.model_record(model_cfg, dueling, env.observation_spec),
    )


# ------------------------------------------------------------------ checkpoint: save and resume
def dqn_checkpoint(p: DQNParts, cfg: DictConfig, run_dir: str, record: dict, counters: RunCounters) -> None:
    """The full run state, the replay buffer included: memmap dumps (buffer.on_disk=true) or the
    compact replay_buffer.pt of replay_io, written before checkpoint.pt (which names its frames)."""
    buffer_dir, buffer_file = None, None
    if cfg.buffer.on_disk and len(p.rb):
        buffer_dir = os.path.join(run_dir, "replay_buffer")
        p.rb.dumps(buffer_dir)
    elif not cfg.buffer.on_disk:
        save_replay_buffer(p.rb, os.path.join(run_dir, REPLAY_FILE), counters.frames)
        buffer_file = REPLAY_FILE
    single = int(cfg.collector.get("num_workers", 1)) == 1
    write_checkpoint(run_dir, record, counters, {
        "model": p.qnet.state_dict(), "loss": p.loss.state_dict(), "optimizer": p.optimizer.state_dict(),
        "egreedy": p.egreedy.state_dict(),
        # the env and collector state of a single process (workers' envs are not saved)
        "collector_state": collector_state(p.collector, p.env) if single else {},
        "buffer_dir": buffer_dir, "buffer_file": buffer_file,
    }, rng={"buffer": p.rb._rng.get_state()})


def restore_dqn(p: DQNParts, cfg: DictConfig, resume: dict) -> None:
    """Loads a checkpoint's state into freshly built parts: the run continues exactly where it stopped."""
    p.qnet.load_state_dict(resume["model"])
    p.loss.load_state_dict(resume["loss"])
    p.optimizer.load_state_dict(resume["optimizer"])
    p.egreedy.load_state_dict(resume["egreedy"])
    if int(cfg.collector.get("num_workers", 1)) == 1 and resume.get("collector_state"):  # workers restart their envs
        restore_collector_state(p.collector, p.env, resume["collector_state"])
    torch.set_rng_state(resume["rng"]["torch"])
    p.rb._rng.set_state(resume["rng"]["buffer"])
    if resume.get("buffer_dir") and os.path.isdir(resume["buffer_dir"]):
        p.rb.loads(resume["buffer_dir"])
    elif resume.get("buffer_file"):  # the compact in-memory buffer file of replay_io
        load_replay_buffer(p.rb, os.path.join(checkpoint_dir(cfg.resume), resume["buffer_file"]), resume["frames"])


# ------------------------------------------------------------------ collect, update, metrics
def collect(p: DQNParts, batches, counters: RunCounters):
    """The next batch [num_envs, frames_per_batch / num_envs], counted and written to the replay buffer."""
    with timeit("collect"):
        data = next(batches)
    counters.frames += data.numel()
    counters.batches += 1
    with timeit("buffer_extend"):
        p.rb.extend(data.select(*p.buffer_keys, strict=False))  # [num_envs, T]: the buffer transform flattens it
    return data


def update(p: DQNParts, cfg: DictConfig, counters: RunCounters, total_frames: int) -> tuple[list, Any]:
    """optim.num_updates gradient steps once learning has started: (losses, last grad norm)."""
    losses, grad_norm = [], None
    if counters.frames < cfg.collector.learning_starts or cfg.optim.num_updates == 0:
        return losses, grad_norm
    for group in p.optimizer.param_groups:  # optim.lr_end: linear decay over the run's frames
        group["lr"] = learning_rate(counters.frames, total_frames, cfg.optim.lr, cfg.optim.get("lr_end"))
    for _ in range(cfg.optim.num_updates):
        with timeit("sample"):
            sample = p.rb.sample().to(cfg.device)
        with timeit("update"):
            loss_value, grad_norm = p.update(sample)
            p.target_updater.step()
        with timeit("priority"):
            p.rb.update_tensordict_priority(sample)
        counters.updates += 1
        losses.append(loss_value)
    return losses, grad_norm


def step_schedules(p: DQNParts, cfg: DictConfig, frames: int, n: int, total_frames: int) -> None:
    """Epsilon per frame, the importance-sampling exponent beta linearly in frames, the workers' weights."""
    p.egreedy.step(n)
    beta_init, beta_end = cfg.buffer.beta_init, cfg.buffer.beta_end
    p.rb.sampler.beta = beta_init + (beta_end - beta_init) * min(1.0, frames / total_frames)
    if int(cfg.collector.get("num_workers", 1)) > 1:  # the workers act with the new weights and epsilon from now on
        with timeit("weight_sync"):
            p.collector.update_policy_weights_()


def batch_metrics(p: DQNParts, data, losses: list, grad_norm, counters: RunCounters) -> dict[str, float]:
    """train/... of a collected batch; a row in counters.history["train"] when episodes ended in it."""
    nxt = data["next"]
    done = nxt["done"].squeeze(-1)
    metrics = {
        "train/reward_per_step": nxt["reward"].mean().item(),
        "train/coverage": nxt["coverage"].mean().item(),
        "train/mean_sinr_db": nxt["agents", "sinr_db"].mean().item(),
        "train/crash_rate": nxt["agents", "crashed"].float().mean().item(),
        "train/epsilon": p.egreedy.eps.item(),
        "train/lr": p.optimizer.param_groups[0]["lr"],
        "train/beta": p.rb.sampler.beta,
        "train/updates": counters.updates,
        "train/frames_per_s": counters.frames_per_s(),
    }
    if done.any():
        metrics["train/episode_reward"] = nxt["episode_reward"][done].mean().item()
        metrics["train/episode_coverage_score"] = nxt["coverage_score"][done].mean().item()
        metrics["train/episode_fairness"] = nxt["fairness"][done].mean().item()
        counters.history["train"].append({"frames": counters.frames, "coverage_score": metrics["train/episode_coverage_score"],
                                          "episode_reward": metrics["train/episode_reward"]})
    if losses:
        metrics["train/loss"] = torch.stack(losses).mean().item()
        metrics["train/grad_norm"] = float(grad_norm)
    return metrics


def bar_postfix(metrics: dict[str, float]) -> dict[str, str]:
    postfix = {"fps": f"{metrics['train/frames_per_s']:.0f}", "eps": f"{metrics['train/epsilon']:.2f}",
               "cov": f"{metrics['train/coverage']:.3f}"}
    if "train/episode_reward" in metrics:
        postfix["R"] = f"{metrics['train/episode_reward']:.3g}"
    if "eval/coverage_score" in metrics:
        postfix["eval_cov"] = f"{metrics['eval/coverage_score']:.3f}"
    return postfix


# ------------------------------------------------------------------ the DQN loop
def train_dqn(cfg: DictConfig, run_dir: str, *, stop_after_batches: int | None = None, progress: bool = True) -> dict:
    """The DQN family's loop (dqn, double_dqn, dueling_dqn, vdn, qmix): see the module docstring."""
    validate_config(cfg)
    resume = start_run(cfg, run_dir)
    p = build_dqn(cfg, run_dir)
    counters = RunCounters.resumed(resume)
    if resume is not None:
        restore_dqn(p, cfg, resume)
    logger = make_run_logger(cfg, run_dir)
    record = run_record(cfg, p.env_config, p.model_record)
    eval_seeds = [cfg.eval.seed_offset + i for i in range(cfg.eval.num_seeds)]
    next_eval = next_multiple(counters.frames, cfg.eval.every_frames)
    next_ckpt = next_multiple(counters.frames, cfg.checkpoint.every_frames)
    total_frames = p.collector.total_frames  # rounded up to a multiple of frames_per_batch
    stop = StopSignals()  # SIGINT / SIGTERM: finish the batch, checkpoint, stop
    bar, quiet_bar = progress_bar(total_frames, counters.frames, progress)
    timeit.erase()
    batches, batches_this_call, counters.started = iter(p.collector), 0, time.perf_counter()
    try:
        while counters.frames < total_frames:
            data = collect(p, batches, counters)
            batches_this_call += 1
            losses, grad_norm = update(p, cfg, counters, total_frames)
            step_schedules(p, cfg, counters.frames, data.numel(), total_frames)
            with timeit("log"):
                metrics = batch_metrics(p, data, losses, grad_norm, counters)
                if counters.frames >= next_eval or counters.frames >= total_frames:
                    validate_dqn(p, cfg, counters, metrics, eval_seeds)
                    next_eval += cfg.eval.every_frames
                log_metrics(logger, metrics, counters.frames)
                bar.update(data.numel())
                bar.set_postfix(bar_postfix(metrics))
            interrupted = stop.requested or (stop_after_batches is not None and batches_this_call >= stop_after_batches)
            if counters.frames >= next_ckpt or interrupted:
                dqn_checkpoint(p, cfg, run_dir, record, counters)
                next_ckpt = next_multiple(counters.frames, cfg.checkpoint.every_frames)
            if interrupted:
                bar.close()
                p.collector.shutdown()
                return stopped_in_training(stop, run_dir, counters.frames, total_frames, logger)
        train_time_s = counters.train_time_s()
        dqn_checkpoint(p, cfg, run_dir, record, counters)
        p.collector.shutdown()
    except BaseException:
        stop.restore()
        raise
    finally:
        bar.close()
        quiet_bar.close()
    return finish_dqn(p, cfg, run_dir, logger, record, counters, train_time_s, stop)


def validate_dqn(p: DQNParts, cfg: DictConfig, counters: RunCounters, metrics: dict, eval_seeds: list[int]) -> None:
    """phases.validate_and_select of the greedy Q-policy (eval.keep_best keeps the best evaluation's weights)."""
    validate_and_select(p.actor, p.eval_config, eval_seeds, cfg.device, counters.frames, metrics, counters,
                        p.qnet if cfg.eval.get("keep_best", False) else None)


def finish_dqn(p: DQNParts, cfg: DictConfig, run_dir: str, logger, record: dict, counters: RunCounters,
               train_time_s: float, stop: StopSignals) -> dict:
    """The final greedy evaluation (phases.finish_run) of the kept policy: the selected weights if any."""
    run_info = {"frames": counters.frames, "updates": counters.updates, "train_time_s": train_time_s,
                "loss": cfg.loss.name, "buffer_bytes_per_frame": buffer_bytes_per_frame(p.rb)}
    if counters.best is not None:  # eval.keep_best: the best evaluation's weights are the run's policy
        run_info["selected"] = select_best(counters.best, p.qnet, record, "model", run_dir)
    return finish_run(
        p.actor, p.eval_config, cfg, cfg.device, run_dir, logger, counters.history, run_info=run_info,
        title=f"{cfg.loss.name}, {p.env_config.observation} observation, K={p.env_config.num_uavs}",
        logged=("coverage_score", "fairness", "mean_sinr_db", "episode_reward", "crash_rate"), signals=stop,
    )


register_loop("dqn", train_dqn)


# ------------------------------------------------------------------ small helpers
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

"""The DRL-EC3 train loop (centralised DDPG), one function read top to bottom.

    collect a batch of frames with the actor + annealed Gaussian noise
    -> add the per-UAV mean of the drl_ec3 reward as the learning signal, write to the buffer
    -> num_updates times: sample 1024, DDPGLoss (critic TD target from the target actor and
       target critic, gamma 0.9; actor loss -Q(s, mu(s))), Adam steps (L2 weight decay),
       soft target update tau 0.001
    -> anneal the noise, log, evaluate greedily on held-out seeds, checkpoint.

Reuses the DQN pipeline's builders (make_env_config, make_env, make_collector, make_logger),
its checkpoint format helpers, its greedy evaluation and run-folder outputs.
"""

from __future__ import annotations

import os
import time
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl._utils import timeit
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import DDPGLoss, SoftUpdate
from tqdm import tqdm

from uav_torchrl.ddpg.models import ACTION_KEY, make_ec3_actor, make_ec3_critic, wrap_action
from uav_torchrl.training import builders as B
from uav_torchrl.training.checkpoint import collector_state, load_checkpoint, restore_collector_state
from uav_torchrl.training.phases import (
    RunCounters, StopSignals, checkpoint_dir, finish_run, log_metrics, make_run_logger, next_multiple, progress_bar,
    run_record, select_best, start_run, stopped_in_training, validate_and_select, validate_common, write_checkpoint,
)
from uav_torchrl.training.replay_io import FILENAME as REPLAY_FILE, load_replay_buffer, save_replay_buffer

ALGORITHM = "drl_ec3"
REWARD_KEY = "ec3_reward"  # per-UAV mean of ("agents", "reward"): the team term minus the crash share
BUFFER_KEYS = ["state", ("agents", "action"), ("next", "state"), ("next", REWARD_KEY), ("next", "done"),
               ("next", "terminated")]


def validate_config(cfg: DictConfig) -> None:
    """Bad inputs raise a one-line ValueError before anything is written (phases.validate_common, then DDPG's)."""
    config = B.make_env_config(cfg.env)
    if config.action_mode != "continuous":
        raise ValueError(f"env.action_mode={config.action_mode!r}: DRL-EC3 needs 'continuous'")
    validate_common(cfg)
    for name in ("buffer.size", "buffer.batch_size"):
        section, field = name.split(".")
        value = cfg[section][field]
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ValueError(f"{name}={value!r}: must be a positive integer")
    if not 0 < cfg.loss.gamma <= 1 or not 0 < cfg.loss.tau <= 1:
        raise ValueError(f"loss.gamma={cfg.loss.gamma}, loss.tau={cfg.loss.tau}: both must lie in (0, 1]")


def make_exploration(actor, action_spec, noise_cfg, annealing_batches: int):
    """Actor + AdditiveGaussianModule (std per action dim: direction_std_rad, fraction_std, times
    sigma) + the projection back into the bounds: the direction wrapped modulo 2 pi, the fraction
    clamped (clamping the direction too would pile the noise up at +-pi, i.e. push UAVs west)."""
    noise = AdditiveGaussianModule(
        spec=action_spec,
        sigma_init=float(noise_cfg.sigma_init),
        sigma_end=float(noise_cfg.sigma_end),
        annealing_num_steps=max(1, int(annealing_batches)),
        std=[float(noise_cfg.direction_std_rad), float(noise_cfg.fraction_std)],
        action_key=("agents", "action"),
        safe=False,
    )
    project = TensorDictModule(wrap_action, in_keys=[ACTION_KEY], out_keys=[ACTION_KEY])
    return TensorDictSequential(actor, noise, project), noise


def ec3_checkpoint(env_config, cfg, actor, critic, extra: dict[str, Any]) -> dict[str, Any]:
    """A plain-dict checkpoint (loads with weights_only=True) in the DQN pipeline's format."""
    model_cfg = {"hidden": list(cfg.model.hidden), "head": str(cfg.model.get("head", "angle"))}
    return {**run_record(cfg, env_config, model_cfg, algorithm=ALGORITHM),
            "actor": actor.state_dict(), "critic": critic.state_dict(), **extra}


def train(cfg: DictConfig, run_dir: str, *, stop_after_batches: int | None = None, progress: bool = True) -> dict:
    """Train DRL-EC3; write config.yaml, checkpoint.pt, replay_buffer.pt, metrics.json, learning_curve.png
    (+ wandb/). ``cfg.resume=PATH`` continues a stopped run exactly; ``stop_after_batches`` stops as if
    interrupted after that many batches of this call (the resume test)."""
    # Adam's moments and the actor's gradients drift into denormal floats (< 1.2e-38; ~12,000 of them
    # after 1,360 updates), slow on CPU: flushing them took 25,600 frames on the paper hall from 307 to
    # 61 s. The flag is process-wide, so it is set back to torch's default afterwards.
    torch.set_flush_denormal(True)
    try:
        return _train(cfg, run_dir, progress, stop_after_batches)
    finally:
        torch.set_flush_denormal(False)


def _train(cfg: DictConfig, run_dir: str, progress: bool, stop_after_batches: int | None) -> dict:
    validate_config(cfg)
    if cfg.get("resume") and (algorithm := load_checkpoint(cfg.resume).get("algorithm")) != ALGORITHM:
        raise ValueError(f"resume={cfg.resume!r}: not a DRL-EC3 checkpoint (algorithm {algorithm!r})")
    resume = start_run(cfg, run_dir)
    device = cfg.device

    # ---- hyperparameters, all visible here
    total_frames = cfg.collector.total_frames
    frames_per_batch = cfg.collector.frames_per_batch
    num_envs = cfg.collector.num_envs
    learning_starts = cfg.collector.learning_starts
    num_updates = cfg.optim.num_updates
    hidden = tuple(cfg.model.hidden)
    reward_scale = float(cfg.loss.reward_scale)

    # ---- env, actor, critic, exploration, collector, buffer, loss, target updater, optimizers
    env_config = B.make_env_config(cfg.env)
    env = B.make_env(env_config, num_envs, device=device, seed=cfg.seed)
    action_spec = env.base_env.full_action_spec_unbatched
    actor = make_ec3_actor(env_config, hidden, str(cfg.model.get("head", "angle"))).to(device)
    critic = make_ec3_critic(env_config, hidden, bool(cfg.model.get("critic_targets", False))).to(device)
    num_batches = -(-total_frames // frames_per_batch)
    policy, noise = make_exploration(actor, action_spec, cfg.exploration,
                                     int(cfg.exploration.annealing_fraction * num_batches))
    noise = noise.to(device)
    collector = B.make_collector(env, policy, frames_per_batch, total_frames, device=device)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer.size, device=device),
                                batch_size=cfg.buffer.batch_size)
    loss = DDPGLoss(actor, critic, loss_function=cfg.loss.loss_function, delay_actor=True, delay_value=True)
    loss.set_keys(reward=REWARD_KEY)
    loss.make_value_estimator(gamma=cfg.loss.gamma)
    target_updater = SoftUpdate(loss, tau=cfg.loss.tau)
    actor_optim = torch.optim.Adam(loss.actor_network_params.flatten_keys().values(),
                                   lr=cfg.optim.actor_lr, weight_decay=cfg.optim.actor_weight_decay)
    critic_optim = torch.optim.Adam(loss.value_network_params.flatten_keys().values(),
                                    lr=cfg.optim.critic_lr, weight_decay=cfg.optim.critic_weight_decay)
    logger = make_run_logger(cfg, run_dir)
    eval_seeds = [cfg.eval.seed_offset + i for i in range(cfg.eval.num_seeds)]

    counters = RunCounters.resumed(resume)
    counters.history.setdefault("loss", [])
    if resume is not None:  # continue exactly where the checkpoint stopped
        actor.load_state_dict(resume["actor"])
        critic.load_state_dict(resume["critic"])
        loss.load_state_dict(resume["loss"])
        actor_optim.load_state_dict(resume["actor_optimizer"])
        critic_optim.load_state_dict(resume["critic_optimizer"])
        noise.load_state_dict(resume["noise"])
        restore_collector_state(collector, env, resume["collector_state"])
        torch.set_rng_state(resume["rng"]["torch"])
        load_replay_buffer(rb, os.path.join(checkpoint_dir(cfg.resume), resume["buffer_file"]), resume["frames"])
    keep_best = bool(cfg.eval.get("keep_best", False))
    next_eval = next_multiple(counters.frames, cfg.eval.every_frames)
    record = {k: v for k, v in ec3_checkpoint(env_config, cfg, actor, critic, {}).items() if k not in ("actor", "critic")}

    def checkpoint() -> None:  # the compact replay buffer first; checkpoint.pt names its frames
        save_replay_buffer(rb, os.path.join(run_dir, REPLAY_FILE), counters.frames)
        write_checkpoint(run_dir, record, counters, {
            "actor": actor.state_dict(), "critic": critic.state_dict(),
            "loss": loss.state_dict(), "actor_optimizer": actor_optim.state_dict(),
            "critic_optimizer": critic_optim.state_dict(), "noise": noise.state_dict(),
            "collector_state": collector_state(collector, env), "buffer_file": REPLAY_FILE,
        })

    # SIGINT / SIGTERM: finish the current batch, write a checkpoint, stop (resume=PATH continues exactly);
    # during the final evaluation: stop there. The wall-clock budget max_train_time_s ends training early
    # and still runs the final evaluation.
    stop = StopSignals()
    max_time_s = cfg.collector.get("max_train_time_s")
    next_ckpt = next_multiple(counters.frames, cfg.checkpoint.every_frames)
    stopped_early = False
    batches_this_call = 0

    timeit.erase()
    bar, quiet_bar = progress_bar(collector.total_frames, counters.frames, progress)
    counters.started = time.perf_counter()
    try:
        for data in collector:  # [num_envs, frames_per_batch / num_envs]
            n = data.numel()
            counters.frames += n
            counters.batches += 1
            batches_this_call += 1
            with timeit("buffer_extend"):
                nxt = data["next"]
                nxt[REWARD_KEY] = reward_scale * nxt["agents", "reward"].mean(-2)  # [B, T, 1]
                rb.extend(data.reshape(-1).select(*BUFFER_KEYS))

            # ---- learning: critic step, actor step, soft target update
            critic_losses, actor_losses, qvalues = [], [], []
            if counters.frames >= learning_starts:
                for _ in range(num_updates):
                    with timeit("sample"):
                        sample = rb.sample()
                    with timeit("update"):
                        out = loss(sample)
                        critic_optim.zero_grad()
                        actor_optim.zero_grad()
                        # both backwards before either step (the actor loss reads a detached view
                        # of the critic's weights, which an optimizer step would modify in place)
                        out["loss_value"].backward()
                        out["loss_actor"].backward()
                        critic_optim.step()
                        actor_optim.step()
                        target_updater.step()
                    counters.updates += 1
                    critic_losses.append(out["loss_value"].detach())
                    actor_losses.append(out["loss_actor"].detach())
                    qvalues.append(out["pred_value"].detach().mean())
            noise.step()  # sigma decays linearly per collected batch

            with timeit("log"):
                done = nxt["done"].squeeze(-1)
                metrics = {
                    "train/ec3_reward": nxt[REWARD_KEY].mean().item(),
                    "train/coverage": nxt["coverage"].mean().item(),
                    "train/crash_rate": nxt["agents", "crashed"].float().mean().item(),
                    "train/mean_fraction": data["agents", "action"][..., 1].mean().item(),
                    "train/sigma": noise.sigma.item(),
                    "train/updates": counters.updates,
                    "train/frames_per_s": counters.frames_per_s(),
                }
                if done.any():
                    metrics["train/episode_coverage_score"] = nxt["coverage_score"][done].mean().item()
                    metrics["train/episode_fairness"] = nxt["fairness"][done].mean().item()
                    counters.history["train"].append({"frames": counters.frames,
                                                      "coverage_score": metrics["train/episode_coverage_score"]})
                if critic_losses:
                    metrics["train/loss_value"] = torch.stack(critic_losses).mean().item()
                    metrics["train/loss_actor"] = torch.stack(actor_losses).mean().item()
                    metrics["train/q_value"] = torch.stack(qvalues).mean().item()
                    counters.history["loss"].append({"frames": counters.frames, "loss_value": metrics["train/loss_value"],
                                                     "loss_actor": metrics["train/loss_actor"]})
                if counters.frames >= next_eval:
                    validate_and_select(actor, env_config, eval_seeds, device, counters.frames, metrics, counters,
                                        actor if keep_best else None)
                    next_eval += cfg.eval.every_frames
                log_metrics(logger, metrics, counters.frames)
                bar.update(n)
                postfix = {"fps": f"{metrics['train/frames_per_s']:.0f}", "sigma": f"{metrics['train/sigma']:.2f}",
                           "cov": f"{metrics['train/coverage']:.3f}", "frac": f"{metrics['train/mean_fraction']:.2f}"}
                if "eval/coverage_score" in metrics:
                    postfix["eval_cov"] = f"{metrics['eval/coverage_score']:.3f}"
                bar.set_postfix(postfix)
            if counters.frames >= next_ckpt:
                checkpoint()
                next_ckpt += cfg.checkpoint.every_frames
            if stop.requested or (stop_after_batches is not None and batches_this_call >= stop_after_batches):
                checkpoint()
                bar.close()
                return stopped_in_training(stop, run_dir, counters.frames, collector.total_frames, logger)
            if max_time_s is not None and counters.train_time_s() > max_time_s:
                tqdm.write(f"stopping at {counters.frames} frames (collector.max_train_time_s={max_time_s}); "
                           "checkpoint and final evaluation follow")
                stopped_early = True
                break
        train_time_s = counters.train_time_s()
        checkpoint()
    except BaseException:
        stop.restore()
        raise
    finally:
        bar.close()
        quiet_bar.close()
        collector.shutdown()

    # ---- final greedy evaluation on held-out seeds, of the kept policy
    run_info = {"frames": counters.frames, "updates": counters.updates, "stopped_early": stopped_early,
                "train_time_s": train_time_s, "loss": ALGORITHM}
    if keep_best and counters.best is not None:
        run_info["selected"] = select_best(counters.best, actor, record, "actor", run_dir)
    return finish_run(
        actor, env_config, cfg, device, run_dir, logger, counters.history,
        run_info=run_info,
        title=f"DRL-EC3 (DDPG), K={env_config.num_uavs}, {env_config.area_m:g} m area",
        logged=("coverage_score", "fairness", "episode_reward", "crash_rate", "energy_m"),
        signals=stop,
    )

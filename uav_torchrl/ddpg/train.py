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
from omegaconf import DictConfig, OmegaConf
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl._utils import timeit
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import DDPGLoss, SoftUpdate
from tqdm import tqdm

from uav_torchrl.ddpg.models import ACTION_KEY, make_ec3_actor, make_ec3_critic, wrap_action
from uav_torchrl.training import builders as B
from uav_torchrl.training.checkpoint import (
    FORMAT, collector_state, load_checkpoint, restore_collector_state, save_checkpoint,
)
from uav_torchrl.training.replay_io import FILENAME as REPLAY_FILE, load_replay_buffer, save_replay_buffer
from uav_torchrl.training.train import (
    StopSignals, check_learning_starts, check_resume_config, finish_run,
    library_logs_through, periodic_evaluation, select_best, track_best,
)

ALGORITHM = "drl_ec3"
REWARD_KEY = "ec3_reward"  # per-UAV mean of ("agents", "reward"): the team term minus the crash share
BUFFER_KEYS = ["state", ("agents", "action"), ("next", "state"), ("next", REWARD_KEY), ("next", "done"),
               ("next", "terminated")]


def validate_config(cfg: DictConfig) -> None:
    """Bad inputs raise a one-line ValueError before anything is written."""
    config = B.make_env_config(cfg.env)
    if config.action_mode != "continuous":
        raise ValueError(f"env.action_mode={config.action_mode!r}: DRL-EC3 needs 'continuous'")
    for name in ("collector.num_envs", "collector.frames_per_batch", "collector.total_frames", "buffer.size",
                 "buffer.batch_size"):
        section, field = name.split(".")
        value = cfg[section][field]
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ValueError(f"{name}={value!r}: must be a positive integer")
    check_learning_starts(cfg.collector.total_frames, cfg.collector.learning_starts)
    if cfg.collector.frames_per_batch % cfg.collector.num_envs:
        raise ValueError(f"collector.frames_per_batch={cfg.collector.frames_per_batch}: must be a multiple of "
                         f"collector.num_envs={cfg.collector.num_envs}")
    if not 0 < cfg.loss.gamma <= 1 or not 0 < cfg.loss.tau <= 1:
        raise ValueError(f"loss.gamma={cfg.loss.gamma}, loss.tau={cfg.loss.tau}: both must lie in (0, 1]")
    if cfg.logger.backend not in ("wandb", "csv", "none"):
        raise ValueError(f"unknown logger {cfg.logger.backend!r}; available: ['wandb', 'csv', 'none']")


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
    return {
        "format": FORMAT,
        "algorithm": ALGORITHM,
        "env_config": env_config.to_dict(),
        "cfg": OmegaConf.to_container(cfg, resolve=True),
        "model_cfg": {"hidden": list(cfg.model.hidden), "head": str(cfg.model.get("head", "angle"))},
        "actor": actor.state_dict(),
        "critic": critic.state_dict(),
        **extra,
    }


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
    resume = load_checkpoint(cfg.resume) if cfg.get("resume") else None
    if resume is not None:
        check_resume_config(cfg, resume["cfg"], cfg.resume)
        if resume.get("algorithm") != ALGORITHM:
            raise ValueError(f"resume={cfg.resume!r}: not a DRL-EC3 checkpoint (algorithm {resume.get('algorithm')!r})")
    torch.set_num_threads(int(cfg.num_threads))
    torch.manual_seed(cfg.seed)
    device = cfg.device
    os.makedirs(run_dir, exist_ok=True)
    OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"), resolve=True)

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
    logger = B.make_logger(
        cfg.logger.backend, run_dir, cfg.logger.exp_name, mode=cfg.logger.get("mode", "offline"),
        project=cfg.logger.get("project"), group=cfg.logger.get("group"),
        config=OmegaConf.to_container(cfg, resolve=True),
    )
    eval_seeds = [cfg.eval.seed_offset + i for i in range(cfg.eval.num_seeds)]

    frames, updates, batches, elapsed_before = 0, 0, 0, 0.0
    history: dict[str, list] = {"train": [], "eval": [], "loss": []}
    if resume is not None:  # continue exactly where the checkpoint stopped
        actor.load_state_dict(resume["actor"])
        critic.load_state_dict(resume["critic"])
        loss.load_state_dict(resume["loss"])
        actor_optim.load_state_dict(resume["actor_optimizer"])
        critic_optim.load_state_dict(resume["critic_optimizer"])
        noise.load_state_dict(resume["noise"])
        restore_collector_state(collector, env, resume["collector_state"])
        torch.set_rng_state(resume["rng"]["torch"])
        ckpt_dir = cfg.resume if os.path.isdir(cfg.resume) else os.path.dirname(os.path.abspath(cfg.resume))
        load_replay_buffer(rb, os.path.join(ckpt_dir, resume["buffer_file"]), resume["frames"])
        frames, updates, batches = resume["frames"], resume["updates"], resume["batches"]
        elapsed_before, history = resume["elapsed_s"], resume["history"]
    keep_best = bool(cfg.eval.get("keep_best", False))
    best = resume.get("best") if resume else None
    start = time.perf_counter()
    next_eval = (frames // cfg.eval.every_frames + 1) * cfg.eval.every_frames

    def checkpoint() -> None:
        with timeit("checkpoint"):  # the compact replay buffer first; checkpoint.pt names its frames
            save_replay_buffer(rb, os.path.join(run_dir, REPLAY_FILE), frames)
            save_checkpoint(
                ec3_checkpoint(env_config, cfg, actor, critic, {
                    "frames": frames, "updates": updates, "batches": batches,
                    "elapsed_s": elapsed_before + time.perf_counter() - start,
                    "loss": loss.state_dict(), "actor_optimizer": actor_optim.state_dict(),
                    "critic_optimizer": critic_optim.state_dict(), "noise": noise.state_dict(),
                    "collector_state": collector_state(collector, env),
                    "rng": {"torch": torch.get_rng_state()}, "buffer_file": REPLAY_FILE,
                    "history": history, "best": best,
                }),
                os.path.join(run_dir, "checkpoint.pt"),
            )

    # SIGINT / SIGTERM: finish the current batch, write a checkpoint, stop (resume=PATH continues exactly);
    # during the final evaluation: stop there. The wall-clock budget max_train_time_s ends training early
    # and still runs the final evaluation.
    stop = StopSignals()
    max_time_s = cfg.collector.get("max_train_time_s")
    next_ckpt = (frames // cfg.checkpoint.every_frames + 1) * cfg.checkpoint.every_frames
    stopped_early = False
    batches_this_call = 0

    timeit.erase()
    bar = tqdm(total=collector.total_frames, initial=frames, unit="frame", dynamic_ncols=True, disable=not progress)
    quiet_bar = library_logs_through(bar)
    try:
        for data in collector:  # [num_envs, frames_per_batch / num_envs]
            n = data.numel()
            frames += n
            batches += 1
            batches_this_call += 1
            with timeit("buffer_extend"):
                nxt = data["next"]
                nxt[REWARD_KEY] = reward_scale * nxt["agents", "reward"].mean(-2)  # [B, T, 1]
                rb.extend(data.reshape(-1).select(*BUFFER_KEYS))

            # ---- learning: critic step, actor step, soft target update
            critic_losses, actor_losses, qvalues = [], [], []
            if frames >= learning_starts:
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
                    updates += 1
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
                    "train/updates": updates,
                    "train/frames_per_s": (frames - (resume["frames"] if resume else 0)) / max(time.perf_counter() - start, 1e-9),
                }
                if done.any():
                    metrics["train/episode_coverage_score"] = nxt["coverage_score"][done].mean().item()
                    metrics["train/episode_fairness"] = nxt["fairness"][done].mean().item()
                    history["train"].append({"frames": frames, "coverage_score": metrics["train/episode_coverage_score"]})
                if critic_losses:
                    metrics["train/loss_value"] = torch.stack(critic_losses).mean().item()
                    metrics["train/loss_actor"] = torch.stack(actor_losses).mean().item()
                    metrics["train/q_value"] = torch.stack(qvalues).mean().item()
                    history["loss"].append({"frames": frames, "loss_value": metrics["train/loss_value"],
                                            "loss_actor": metrics["train/loss_actor"]})
                if frames >= next_eval:
                    periodic_evaluation(actor, env_config, eval_seeds, device, frames, metrics, history)
                    next_eval += cfg.eval.every_frames
                    if keep_best:
                        best = track_best(best, frames, metrics["eval/coverage_score"], actor.state_dict())
                if logger is not None:
                    for k, v in {**metrics, **timeit.todict(prefix="time")}.items():
                        logger.log_scalar(k, v, step=frames)
                bar.update(n)
                postfix = {"fps": f"{metrics['train/frames_per_s']:.0f}", "sigma": f"{metrics['train/sigma']:.2f}",
                           "cov": f"{metrics['train/coverage']:.3f}", "frac": f"{metrics['train/mean_fraction']:.2f}"}
                if "eval/coverage_score" in metrics:
                    postfix["eval_cov"] = f"{metrics['eval/coverage_score']:.3f}"
                bar.set_postfix(postfix)
            if frames >= next_ckpt:
                checkpoint()
                next_ckpt += cfg.checkpoint.every_frames
            if stop.requested or (stop_after_batches is not None and batches_this_call >= stop_after_batches):
                checkpoint()
                bar.close()
                tqdm.write(f"{stop.name or 'stopped'} at {frames} of {collector.total_frames} frames: checkpoint "
                           f"written to {run_dir}/checkpoint.pt (continue with resume={run_dir})")
                stop.restore()
                return {"interrupted": True, "frames": frames}
            if max_time_s is not None and elapsed_before + time.perf_counter() - start > max_time_s:
                tqdm.write(f"stopping at {frames} frames (collector.max_train_time_s={max_time_s}); "
                           "checkpoint and final evaluation follow")
                stopped_early = True
                break
        train_time_s = elapsed_before + time.perf_counter() - start
        checkpoint()
    except BaseException:
        stop.restore()
        raise
    finally:
        bar.close()
        quiet_bar.close()
        collector.shutdown()

    # ---- final greedy evaluation on held-out seeds, of the kept policy
    run_info = {"frames": frames, "updates": updates, "stopped_early": stopped_early,
                "train_time_s": train_time_s, "loss": ALGORITHM}
    if keep_best and best is not None:
        record = {k: v for k, v in ec3_checkpoint(env_config, cfg, actor, critic, {}).items() if k not in ("actor", "critic")}
        run_info["selected"] = select_best(best, actor, record, "actor", run_dir)
    return finish_run(
        actor, env_config, cfg, device, run_dir, logger, history,
        run_info=run_info,
        title=f"DRL-EC3 (DDPG), K={env_config.num_uavs}, {env_config.area_m:g} m area",
        logged=("coverage_score", "fairness", "episode_reward", "crash_rate", "energy_m"),
        signals=stop,
    )

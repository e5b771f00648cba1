"""DRL-EC3 (Liu et al., IEEE JSAC 36(9), 2018): centralised DDPG as a ``Learner`` (loss.name=drl_ec3,
recipes/ddpg_ec3_train.py).

    collect   a batch of frames with the actor + annealed Gaussian noise
    learn     add the per-UAV mean of the drl_ec3 reward (x loss.reward_scale) as the learning signal,
              write to the buffer; once collector.learning_starts frames are in, optim.num_updates
              times: sample, DDPGLoss (critic TD target from the target actor and target critic;
              actor loss -Q(s, mu(s))), Adam steps (L2 weight decay), soft target update; anneal the noise
    state     the networks, optimizers, noise, the collector and env state, the compact replay buffer
"""

from __future__ import annotations

from typing import Any

import torch
from omegaconf import DictConfig
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl._utils import timeit
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import DDPGLoss, SoftUpdate

from uav_torchrl.algorithms import parts as P
from uav_torchrl.algorithms.base import Learner, check_section, config_schema, positive_int, positive_number
from uav_torchrl.checkpoint import load_checkpoint
from uav_torchrl.models.ec3 import ACTION_KEY, make_ec3_actor, make_ec3_critic, wrap_action
from uav_torchrl.policies import EC3_ALGORITHM
from uav_torchrl.algorithms.replay_io import load_run_buffer, save_run_buffer

REWARD_KEY = "ec3_reward"  # per-UAV mean of ("agents", "reward"): the team term minus the crash share
BUFFER_KEYS = ["state", ("agents", "action"), ("next", "state"), ("next", REWARD_KEY), ("next", "done"),
               ("next", "terminated")]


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


class DDPG(Learner):
    """DRL-EC3's centralised DDPG (module docstring)."""

    config_keys = ("loss", "model", "buffer", "exploration", "optim", "collector.learning_starts")
    weights_key = "actor"
    logged = ("coverage_score", "fairness", "episode_reward", "crash_rate", "energy_m")
    record_extra = {"algorithm": EC3_ALGORITHM}

    @staticmethod
    def validate(cfg: DictConfig) -> None:
        config = P.make_env_config(cfg.env)
        if config.action_mode != "continuous":
            raise ValueError(f"env.action_mode={config.action_mode!r}: DRL-EC3 needs 'continuous'")
        check_section(cfg, "loss", config_schema("ddpg_ec3_train.yaml", "loss"))
        positive_int("buffer.size", cfg.buffer.size)
        positive_int("buffer.batch_size", cfg.buffer.batch_size)
        positive_int("optim.num_updates", cfg.optim.num_updates)
        for key in ("actor_lr", "critic_lr"):
            positive_number(f"optim.{key}", cfg.optim[key])
        if not 0 < cfg.loss.gamma <= 1 or not 0 < cfg.loss.tau <= 1:
            raise ValueError(f"loss.gamma={cfg.loss.gamma}, loss.tau={cfg.loss.tau}: both must lie in (0, 1]")
        if cfg.get("resume") and (algorithm := load_checkpoint(cfg.resume).get("algorithm")) != EC3_ALGORITHM:
            raise ValueError(f"resume={cfg.resume!r}: not a DRL-EC3 checkpoint (algorithm {algorithm!r})")

    def __init__(self, cfg: DictConfig, run_dir: str) -> None:
        # Adam's moments and the actor's gradients drift into denormal floats (< 1.2e-38; ~12,000 of them
        # after 1,360 updates), slow on CPU: flushing them took 25,600 frames on the paper hall from 307 to
        # 61 s. The flag is process-wide: close() sets it back to torch's default.
        torch.set_flush_denormal(True)
        self.cfg, self.run_dir, device = cfg, run_dir, cfg.device
        c = cfg.collector
        self.env_config = self.eval_config = P.make_env_config(cfg.env)
        self.env = env = P.make_env(self.env_config, c.num_envs, device=device, seed=cfg.seed)
        action_spec = env.base_env.full_action_spec_unbatched
        hidden, head = tuple(cfg.model.hidden), str(cfg.model.get("head", "angle"))
        self.actor = make_ec3_actor(self.env_config, hidden, head).to(device)
        self.critic = make_ec3_critic(self.env_config, hidden, bool(cfg.model.get("critic_targets", False))).to(device)
        num_batches = -(-c.total_frames // c.frames_per_batch)
        policy, noise = make_exploration(self.actor, action_spec, cfg.exploration,
                                         int(cfg.exploration.annealing_fraction * num_batches))
        self.noise = noise.to(device)
        self.collector = P.make_collector(env, policy, c.frames_per_batch, c.total_frames, device=device)
        self.batches = iter(self.collector)
        self.rb = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer.size, device=device),
                                         batch_size=cfg.buffer.batch_size)
        self.loss = DDPGLoss(self.actor, self.critic, loss_function=cfg.loss.loss_function, delay_actor=True,
                             delay_value=True)
        self.loss.set_keys(reward=REWARD_KEY)
        self.loss.make_value_estimator(gamma=cfg.loss.gamma)
        self.target_updater = SoftUpdate(self.loss, tau=cfg.loss.tau)
        o = cfg.optim
        self.actor_optim = torch.optim.Adam(self.loss.actor_network_params.flatten_keys().values(), lr=o.actor_lr,
                                            weight_decay=o.actor_weight_decay)
        self.critic_optim = torch.optim.Adam(self.loss.value_network_params.flatten_keys().values(), lr=o.critic_lr,
                                             weight_decay=o.critic_weight_decay)
        self.model_record = {"hidden": list(hidden), "head": head}
        self.policy, self.weights = self.actor, self.actor
        self.total_frames = self.collector.total_frames
        self.frames = 0
        self.title = f"DRL-EC3 (DDPG), K={self.env_config.num_uavs}, {self.env_config.area_m:g} m area"

    def collect(self):
        data = next(self.batches)  # [num_envs, frames_per_batch / num_envs]
        return data, data.numel()

    def learn(self, data, counters) -> dict[str, float]:
        cfg = self.cfg
        self.frames = counters.frames
        with timeit("buffer_extend"):
            nxt = data["next"]
            nxt[REWARD_KEY] = float(cfg.loss.reward_scale) * nxt["agents", "reward"].mean(-2)  # [B, T, 1]
            self.rb.extend(data.reshape(-1).select(*BUFFER_KEYS))
        critic_losses, actor_losses, qvalues = [], [], []
        if counters.frames >= cfg.collector.learning_starts:
            for _ in range(cfg.optim.num_updates):
                with timeit("sample"):
                    sample = self.rb.sample()
                with timeit("update"):
                    out = self.loss(sample)
                    self.critic_optim.zero_grad()
                    self.actor_optim.zero_grad()
                    # both backwards before either step (the actor loss reads a detached view
                    # of the critic's weights, which an optimizer step would modify in place)
                    out["loss_value"].backward()
                    out["loss_actor"].backward()
                    self.critic_optim.step()
                    self.actor_optim.step()
                    self.target_updater.step()
                counters.updates += 1
                critic_losses.append(out["loss_value"].detach())
                actor_losses.append(out["loss_actor"].detach())
                qvalues.append(out["pred_value"].detach().mean())
        self.noise.step()  # sigma decays linearly per collected batch
        done = nxt["done"].squeeze(-1)
        metrics = {
            "train/ec3_reward": nxt[REWARD_KEY].mean().item(),
            "train/coverage": nxt["coverage"].mean().item(),
            "train/crash_rate": nxt["agents", "crashed"].float().mean().item(),
            "train/mean_fraction": data["agents", "action"][..., 1].mean().item(),
            "train/sigma": self.noise.sigma.item(),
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
            counters.history.setdefault("loss", []).append(
                {"frames": counters.frames, "loss_value": metrics["train/loss_value"],
                 "loss_actor": metrics["train/loss_actor"]})
        return metrics

    def state(self) -> dict[str, Any]:
        """The networks, optimizers, noise, collector and env, and the compact replay buffer's file."""
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(), "loss": self.loss.state_dict(),
                "actor_optimizer": self.actor_optim.state_dict(), "critic_optimizer": self.critic_optim.state_dict(),
                "noise": self.noise.state_dict(), "collector_state": P.collector_state(self.collector, self.env),
                "buffer_file": save_run_buffer(self.rb, self.run_dir, self.frames)}

    def restore(self, ckpt: dict[str, Any]) -> None:
        self.frames = ckpt["frames"]
        self.actor.load_state_dict(ckpt["actor"])
        self.critic.load_state_dict(ckpt["critic"])
        self.loss.load_state_dict(ckpt["loss"])
        self.actor_optim.load_state_dict(ckpt["actor_optimizer"])
        self.critic_optim.load_state_dict(ckpt["critic_optimizer"])
        self.noise.load_state_dict(ckpt["noise"])
        P.restore_collector_state(self.collector, self.env, ckpt["collector_state"])
        load_run_buffer(self.rb, self.cfg.resume, ckpt)

    def close(self) -> None:
        super().close()
        torch.set_flush_denormal(False)

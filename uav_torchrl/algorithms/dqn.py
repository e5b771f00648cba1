"""The DQN family (dqn, double_dqn, dueling_dqn, vdn, qmix; objectives/) as a ``Learner``.

    set-up    the env, Q-network (model=paper | navigator | a plug-in), epsilon-greedy policy,
              collector, prioritized replay buffer (n-step returns, compact views), loss,
              target updater (SoftUpdate), optimizer (optim.name: adam | sgd)
    collect   a batch of frames (scenario-steps) [num_envs, frames_per_batch / num_envs]
    learn     write it to the replay buffer; once collector.learning_starts frames are in,
              optim.num_updates times: sample, loss (TD target from the target network), a
              gradient step with clipping, the soft target update, priorities from td_error;
              then anneal epsilon and beta
    state     the networks, optimizer, epsilon, the collector and env state, the replay buffer
              (memmap dumps with buffer.on_disk=true, else the compact replay_buffer.pt of replay_io)
"""

from __future__ import annotations

import os
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl._utils import timeit
from torchrl.objectives import SoftUpdate

from uav_torchrl.algorithms import parts as P
from uav_torchrl.algorithms.base import Learner, check_section, config_schema, positive_int, positive_number
from uav_torchrl.algorithms.replay import replay_transforms
from uav_torchrl.algorithms.replay_io import load_run_buffer, save_run_buffer
from uav_torchrl.models.builders import action_mask_key, make_actor, make_qnet, model_name, model_record
from uav_torchrl.objectives import get_loss_entry, make_loss

OPTIMIZERS = ("adam", "sgd")
LOSS_FUNCTIONS = ("l2", "l1", "smooth_l1")


def env_options(cfg: DictConfig) -> dict[str, Any]:
    """make_env's training-only transforms (envs/shaping.py): potential shaping, start curriculum, plan mix."""
    shaping, curriculum = cfg.get("shaping", {}), cfg.get("curriculum", {})
    return {
        "shaping_weight": float(shaping.get("weight", 0.0)), "gamma": float(cfg.loss.gamma),
        "random_start_fraction": float(curriculum.get("random_start_fraction", 0.0)),
        "fixed_plans": tuple(curriculum.get("fixed_plans", ()) or ()),
        "fixed_plan_share": float(curriculum.get("fixed_plan_share", 0.0)),
    }


class DQN(Learner):
    """The DQN family's learner (module docstring)."""

    config_keys = ("loss", "model", "buffer", "exploration", "optim", "shaping", "curriculum", "compile",
                   "collector.num_workers", "collector.learning_starts")

    @staticmethod
    def validate(cfg: DictConfig) -> None:
        get_loss_entry(cfg.loss.name)
        if ":" not in str(cfg.loss.name):
            check_section(cfg, "loss", config_schema(f"loss/{cfg.loss.name}.yaml"))
            if cfg.loss.loss_function not in LOSS_FUNCTIONS:
                raise ValueError(f"loss.loss_function={cfg.loss.loss_function!r}: allowed values are {', '.join(LOSS_FUNCTIONS)}")
        env_config = P.make_env_config(cfg.env)
        if env_config.action_mode != "discrete":
            raise ValueError(f"env.action_mode={env_config.action_mode!r}: the DQN losses need action_mode=discrete")
        model = model_name(cfg.get("model"))
        if model == "team":
            raise ValueError(f"loss={cfg.loss.name}: model=team trains with loss=mappo or loss=goal_dqn "
                             "(the DQN family trains model=paper or model=navigator)")
        if model == "navigator" and env_config.observation != "local":
            raise ValueError(f"model=navigator reads the egocentric views: set env.observation=local "
                             f"(now {env_config.observation!r})")
        c = cfg.collector
        num_workers = positive_int("collector.num_workers", c.get("num_workers", 1))
        if c.num_envs % num_workers:
            raise ValueError(f"collector.num_envs={c.num_envs}: must be a multiple of collector.num_workers={num_workers}")
        if not isinstance(cfg.get("compile", False), bool):
            raise ValueError(f"compile={cfg.get('compile')!r}: must be true or false")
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
        for key in ("lr", "max_grad_norm"):
            positive_number(f"optim.{key}", cfg.optim[key])
        if cfg.optim.name not in OPTIMIZERS:
            raise ValueError(f"optim.name={cfg.optim.name!r}: unknown; available: {', '.join(OPTIMIZERS)}")
        lr_end = cfg.optim.get("lr_end")
        if lr_end is not None and not (isinstance(lr_end, (int, float)) and 0 <= lr_end):
            raise ValueError(f"optim.lr_end={lr_end!r}: must be null (constant learning rate) or a number >= 0")

    def __init__(self, cfg: DictConfig, run_dir: str) -> None:
        self.cfg, self.run_dir = cfg, run_dir
        c, device = cfg.collector, cfg.device
        self.num_workers = int(c.get("num_workers", 1))  # > 1: MultiSyncCollector, one env per worker
        self.env_config, kwargs = P.make_env_config(cfg.env), env_options(cfg)
        # evaluation env: the training env with eval.env's overrides (e.g. the paper preset's take-off)
        self.eval_config = self.env_config.replace(**dict(cfg.eval.get("env") or {}))
        self.env = env = P.make_env(self.env_config, c.num_envs, device=device, seed=cfg.seed, **kwargs)
        action_spec = env.base_env.full_action_spec_unbatched
        dueling = get_loss_entry(cfg.loss.name).dueling
        model_cfg = OmegaConf.to_container(cfg.model, resolve=True)
        self.qnet = make_qnet(self.env_config, dueling=dueling, head_hidden=model_cfg.get("head_hidden", 128),
                              model=model_cfg, observation_spec=env.observation_spec).to(device)
        self.actor = make_actor(self.env_config, self.qnet, action_spec, model=model_cfg)  # masked: legal moves only
        policy, egreedy = P.make_exploration(
            self.actor, action_spec["agents", "action"], cfg.exploration.eps_init, cfg.exploration.eps_end,
            int(cfg.exploration.annealing_fraction * c.total_frames), mask_key=action_mask_key(model_cfg))
        self.egreedy = egreedy.to(device)
        env_fns = None
        if self.num_workers > 1:  # the main env above only provides specs and the loss's action spec
            env_fns = P.worker_env_fns(self.env_config, c.num_envs, self.num_workers, device=device, seed=cfg.seed,
                                       env_kwargs=kwargs)
        self.collector = P.make_collector(env, policy, c.frames_per_batch, c.total_frames, device=device,
                                          num_workers=self.num_workers, env_fns=env_fns)
        self.batches = iter(self.collector)
        views, rebuilt, state = P.view_transform(env)  # observation=local: views rebuilt on sample
        b = cfg.buffer
        self.rb = P.make_buffer(
            b.size, b.batch_size, b.alpha, b.beta_init, b.on_disk,
            os.path.join(run_dir, "replay_scratch") if b.on_disk else None, seed=cfg.seed,
            device="cpu" if b.on_disk else device,
            # n-step returns (MultiStepTransform), [B, T] -> [B * T] items, views dropped on write
            transform=replay_transforms(int(b.get("n_steps", 1)), cfg.loss.gamma, views),
        )
        self.buffer_keys = P.buffer_keys(self.actor, rebuilt, state)  # views left out, their compact state kept
        loss_kwargs = {k: v for k, v in cfg.loss.items() if k not in ("name", "tau")}
        self.loss = make_loss(cfg.loss.name, self.actor, env.base_env, **loss_kwargs).to(device)
        o = cfg.optim
        optim_kwargs = {k: v for k, v in o.items() if k not in ("name", "lr", "lr_end", "max_grad_norm", "num_updates")}
        self.optimizer = P.make_optimizer(o.name, self.loss.parameters(), o.lr, **optim_kwargs)
        self.target_updater = SoftUpdate(self.loss, tau=cfg.loss.tau)
        # one gradient step: loss (writes td_error), backward, clip, optimizer step; compile=true: torch.compile
        self.update = P.make_update(self.loss, self.optimizer, o.max_grad_norm, compile=bool(cfg.get("compile", False)))
        self.model_record = model_record(model_cfg, dueling, env.observation_spec)
        self.policy, self.weights = self.actor, self.qnet
        self.total_frames = self.collector.total_frames  # rounded up to a multiple of frames_per_batch
        self.frames = 0
        self.title = f"{cfg.loss.name}, {self.env_config.observation} observation, K={self.env_config.num_uavs}"

    # ---------------------------------------------------------------- collect and learn
    def collect(self):
        data = next(self.batches)
        return data, data.numel()

    def learn(self, data, counters) -> dict[str, float]:
        self.frames = counters.frames  # what the replay buffer file is checked against on resume
        with timeit("buffer_extend"):
            self.rb.extend(data.select(*self.buffer_keys, strict=False))  # [num_envs, T]: the transform flattens it
        losses, grad_norm = self.updates(counters)
        self.step_schedules(counters.frames, data.numel())
        return self.batch_metrics(data, losses, grad_norm, counters)

    def updates(self, counters) -> tuple[list, Any]:
        """optim.num_updates gradient steps once learning has started: (losses, last grad norm)."""
        cfg, losses, grad_norm = self.cfg, [], None
        if counters.frames < cfg.collector.learning_starts or cfg.optim.num_updates == 0:
            return losses, grad_norm
        for group in self.optimizer.param_groups:  # optim.lr_end: linear decay over the run's frames
            group["lr"] = learning_rate(counters.frames, self.total_frames, cfg.optim.lr, cfg.optim.get("lr_end"))
        for _ in range(cfg.optim.num_updates):
            with timeit("sample"):
                sample = self.rb.sample().to(cfg.device)
            with timeit("update"):
                loss_value, grad_norm = self.update(sample)
                self.target_updater.step()
            with timeit("priority"):
                self.rb.update_tensordict_priority(sample)
            counters.updates += 1
            losses.append(loss_value)
        return losses, grad_norm

    def step_schedules(self, frames: int, n: int) -> None:
        """Epsilon per frame, the importance-sampling exponent beta linearly in frames, the workers' weights."""
        self.egreedy.step(n)
        b = self.cfg.buffer
        self.rb.sampler.beta = b.beta_init + (b.beta_end - b.beta_init) * min(1.0, frames / self.total_frames)
        if self.num_workers > 1:  # the workers act with the new weights and epsilon from now on
            with timeit("weight_sync"):
                self.collector.update_policy_weights_()

    def batch_metrics(self, data, losses: list, grad_norm, counters) -> dict[str, float]:
        """train/... of a collected batch; a row in counters.history["train"] when episodes ended in it."""
        nxt = data["next"]
        done = nxt["done"].squeeze(-1)
        metrics = {
            "train/reward_per_step": nxt["reward"].mean().item(),
            "train/coverage": nxt["coverage"].mean().item(),
            "train/mean_sinr_db": nxt["agents", "sinr_db"].mean().item(),
            "train/crash_rate": nxt["agents", "crashed"].float().mean().item(),
            "train/epsilon": self.egreedy.eps.item(),
            "train/lr": self.optimizer.param_groups[0]["lr"],
            "train/beta": self.rb.sampler.beta,
        }
        if done.any():
            metrics["train/episode_reward"] = nxt["episode_reward"][done].mean().item()
            metrics["train/episode_coverage_score"] = nxt["coverage_score"][done].mean().item()
            metrics["train/episode_fairness"] = nxt["fairness"][done].mean().item()
            counters.history["train"].append({"frames": counters.frames,
                                              "coverage_score": metrics["train/episode_coverage_score"],
                                              "episode_reward": metrics["train/episode_reward"]})
        if losses:
            metrics["train/loss"] = torch.stack(losses).mean().item()
            metrics["train/grad_norm"] = float(grad_norm)
        return metrics

    # ---------------------------------------------------------------- checkpoint
    def state(self) -> dict[str, Any]:
        """The full run state, the replay buffer included: memmap dumps (buffer.on_disk=true) or the
        compact replay_buffer.pt of replay_io, written before checkpoint.pt (which names its frames)."""
        buffer_dir, buffer_file = None, None
        if self.cfg.buffer.on_disk and len(self.rb):
            buffer_dir = os.path.join(self.run_dir, "replay_buffer")
            self.rb.dumps(buffer_dir)
        elif not self.cfg.buffer.on_disk:
            buffer_file = save_run_buffer(self.rb, self.run_dir, self.frames)
        return {
            "model": self.qnet.state_dict(), "loss": self.loss.state_dict(), "optimizer": self.optimizer.state_dict(),
            "egreedy": self.egreedy.state_dict(),
            # the env and collector state of a single process (workers' envs are not saved)
            "collector_state": P.collector_state(self.collector, self.env) if self.num_workers == 1 else {},
            "buffer_dir": buffer_dir, "buffer_file": buffer_file, "buffer_rng": self.rb._rng.get_state(),
        }

    def restore(self, ckpt: dict[str, Any]) -> None:
        """A checkpoint's state into the freshly built parts: the run continues exactly where it stopped."""
        self.frames = ckpt["frames"]
        self.qnet.load_state_dict(ckpt["model"])
        self.loss.load_state_dict(ckpt["loss"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.egreedy.load_state_dict(ckpt["egreedy"])
        if self.num_workers == 1 and ckpt.get("collector_state"):  # workers restart their envs
            P.restore_collector_state(self.collector, self.env, ckpt["collector_state"])
        self.rb._rng.set_state(ckpt["buffer_rng"])
        if ckpt.get("buffer_dir") and os.path.isdir(ckpt["buffer_dir"]):
            self.rb.loads(ckpt["buffer_dir"])
        elif ckpt.get("buffer_file"):  # the compact in-memory buffer file of replay_io
            load_run_buffer(self.rb, self.cfg.resume, ckpt)

    def run_info(self) -> dict[str, Any]:
        return {"buffer_bytes_per_frame": buffer_bytes_per_frame(self.rb)}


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

"""The learners' shared builders, each a few lines over a TorchRL part: env, collector, replay buffer,
exploration, optimizer, gradient step, and the collector state a checkpoint keeps."""

from __future__ import annotations

import functools
import os
import shutil
from typing import Any, Callable, Mapping

import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictPrioritizedReplayBuffer
from torchrl.envs import Compose, RewardSum, TransformedEnv
from torchrl.modules import EGreedyModule
from torchrl.weight_update import SharedMemWeightSyncScheme

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.envs.goals import GoalActions
from uav_torchrl.envs.shaping import PotentialShaping, StartCurriculum, mix_plan_pool

# What the replay buffer keeps of each transition (observations once per scenario, not per UAV).
BUFFER_KEYS = [
    "observation",
    "state",
    ("agents", "observation"),
    ("agents", "action"),
    ("next", "observation"),
    ("next", "state"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "agents", "observation"),
    ("next", "agents", "reward"),
    ("next", "agents", "done"),
    ("next", "agents", "terminated"),
]


def buffer_keys(actor, rebuilt=(), state=()) -> list:
    """What the buffer keeps: BUFFER_KEYS plus the actor's inputs (root and "next"), e.g. the
    navigator's legal-move masks (the mask at "next" bounds the TD target's max).

    rebuilt: inputs the buffer's transform rebuilds on sample (the per-UAV views), left out;
    state: the compact scenario state they are rebuilt from, kept instead (root and "next").
    """
    keys = list(BUFFER_KEYS)
    for key in [*[k for k in actor.in_keys if k not in rebuilt], *state]:
        for k in (key, ("next", *((key,) if isinstance(key, str) else key))):
            if k not in keys:
                keys.append(k)
    return keys


def view_transform(env):
    """The env's replay transform that rebuilds the per-UAV views (observation="local"), else None.

    Returns (transform, rebuilt keys, state keys) for ``make_buffer`` and ``buffer_keys``."""
    base = getattr(env, "base_env", env)
    if base.config.observation != "local":
        return None, (), ()
    from uav_torchrl.envs.views import STATE_KEYS, VIEW_KEYS, RebuildViews

    return RebuildViews(base), tuple(VIEW_KEYS), tuple(STATE_KEYS)


def make_env_config(env_cfg: Mapping[str, Any]) -> UAVEnvConfig:
    """``UAVEnvConfig.paper(**cfg.env)``; a bad field gives UAVEnvConfig's one-line ValueError."""
    return UAVEnvConfig.paper(**dict(env_cfg))


def make_env(
    config: UAVEnvConfig, num_envs: int, device: str = "cpu", seed: int = 0, *,
    shaping_weight: float = 0.0, gamma: float = 0.99, random_start_fraction: float = 0.0,
    fixed_plans: tuple[str, ...] = (), fixed_plan_share: float = 0.0, goals: tuple[int, int] | None = None,
) -> TransformedEnv:
    """The batched env of a learner, seeded with ``seed``.

    ``fixed_plans`` with ``fixed_plan_share`` > 0 (floorplan="generated": that share of the pool
    replaced by the named plans, mix_plan_pool). ``goals=(decision_every, cell_stride)``: the decision
    env of the team learners (GoalActions: each step one decision of ``decision_every`` slots). Else
    an episode-return counter ("episode_reward", the env's team reward) and the training options,
    each a TorchRL transform (envs/shaping.py): ``random_start_fraction`` > 0 (StartCurriculum: that
    share of the resets take off at uniform positions) and ``shaping_weight`` > 0 (PotentialShaping
    with discount ``gamma``; after RewardSum, so "episode_reward" stays the env's own reward).
    """
    env = UAVNavigationEnv(config, num_envs=num_envs, device=device, seed=seed)
    if fixed_plan_share > 0 and fixed_plans:
        mix_plan_pool(env, list(fixed_plans), fixed_plan_share)
    if goals is not None:
        transform = GoalActions(env, *goals)
        transform.set_seed(seed)
        return TransformedEnv(env, transform)
    transforms = [RewardSum(in_keys=["reward"], out_keys=["episode_reward"])]
    if random_start_fraction > 0:
        transforms.insert(0, StartCurriculum(random_start_fraction, seed=seed))
    if shaping_weight > 0:
        transforms.append(PotentialShaping(gamma, shaping_weight))
    return TransformedEnv(env, Compose(*transforms))


def make_exploration(actor, action_spec, eps_init: float, eps_end: float, annealing_frames: int, mask_key=None):
    """Epsilon-greedy per UAV (each UAV explores independently), annealed linearly over frames.

    mask_key: random moves are drawn among the legal ones (TorchRL's ``action_mask_key``)."""
    egreedy = EGreedyModule(
        action_spec,
        eps_init=float(eps_init),
        eps_end=float(eps_end),
        annealing_num_steps=max(1, int(annealing_frames)),
        action_key=("agents", "action"),
        action_mask_key=mask_key,
    )
    return TensorDictSequential(actor, egreedy), egreedy


def make_collector(
    env,
    policy,
    frames_per_batch: int,
    total_frames: int,
    device: str = "cpu",
    *,
    num_workers: int = 1,
    env_fns: list[Callable[[], Any]] | None = None,
):
    """One process (``num_workers=1``: ``Collector`` over ``env``) or ``MultiSyncCollector``.

    With ``num_workers=N > 1`` each worker process builds its own batched env from ``env_fns[i]``
    (picklable, see ``worker_env_fns``) and runs a copy of ``policy``; every batch holds
    ``frames_per_batch`` frames in all, ``frames_per_batch / N`` from each worker, concatenated
    along the scenario dimension (``cat_results=0``), so a batch has the same [num_envs, T] shape
    as with one process. The main process keeps ``num_threads=1`` for its own torch work; call
    ``collector.update_policy_weights_()`` after the updates so the workers act with the new
    weights and epsilon.
    """
    if num_workers == 1:
        return Collector(
            env,
            policy,
            frames_per_batch=frames_per_batch,
            total_frames=total_frames,
            device=device,
            auto_register_policy_transforms=False,
        )
    if env_fns is None or len(env_fns) != num_workers:
        raise ValueError(f"num_workers={num_workers}: pass one env factory per worker (worker_env_fns)")
    return MultiSyncCollector(
        env_fns,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        device=device,
        cat_results=0,
        num_threads=torch.get_num_threads(),  # the main process keeps the threads it was given
        num_sub_threads=1,  # torch.set_num_threads in each worker (worker_env sets it too)
        auto_register_policy_transforms=False,
        # atomic: the workers copy the weights (and epsilon, a buffer) only on update_policy_weights_()
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
    )


def worker_env(
    config: UAVEnvConfig, num_envs: int, device: str, seed: int, num_threads: int = 1, env_kwargs: dict | None = None
) -> TransformedEnv:
    """Env factory run inside a collector worker: sets its torch threads and RNG, then ``make_env``.

    Threads: one intra-op thread per worker (N workers on N cores; more would oversubscribe).
    The worker's global torch RNG (epsilon-greedy draws) is seeded with ``seed`` too.
    """
    torch.set_num_threads(num_threads)
    torch.manual_seed(seed)
    return make_env(config, num_envs, device=device, seed=seed, **(env_kwargs or {}))


def worker_env_fns(
    config: UAVEnvConfig, num_envs: int, num_workers: int, device: str = "cpu", seed: int = 0, num_threads: int = 1,
    env_kwargs: dict | None = None,
) -> list[Callable[[], TransformedEnv]]:
    """``num_workers`` picklable factories (functools.partial of ``worker_env``), each for
    ``num_envs / num_workers`` scenarios; worker i uses seed ``seed + 1000 * (i + 1)``."""
    if num_envs % num_workers:
        raise ValueError(f"collector.num_envs={num_envs}: must be a multiple of collector.num_workers={num_workers}")
    per_worker = num_envs // num_workers
    return [
        functools.partial(worker_env, config, per_worker, device, seed + 1000 * (i + 1), num_threads, env_kwargs)
        for i in range(num_workers)
    ]


def make_buffer(
    size: int, batch_size: int, alpha: float, beta: float, on_disk: bool, scratch_dir: str | None, seed: int,
    device: str = "cpu", transform=None,
) -> TensorDictPrioritizedReplayBuffer:
    """Prioritized replay (proportional, Schaul et al. 2016) on a lazy tensor or memmap storage.

    transform: the buffer's TorchRL transform (``replay.replay_transforms``: n-step returns, the
    [B, T] -> [B * T] flattening, view dropping); None: items are written as given."""
    if on_disk:
        if scratch_dir is not None:
            # the scratch files of an earlier process are stale (checkpoints dump the buffer elsewhere)
            shutil.rmtree(scratch_dir, ignore_errors=True)
            os.makedirs(scratch_dir, exist_ok=True)
        storage = LazyMemmapStorage(size, scratch_dir=scratch_dir)
    else:  # device="cuda": the storage lives on the GPU, samples need no host copy
        storage = LazyTensorStorage(size, device=device)
    generator = torch.Generator().manual_seed(seed)
    return TensorDictPrioritizedReplayBuffer(
        alpha=alpha,
        beta=beta,
        storage=storage,
        batch_size=batch_size,
        priority_key="td_error",
        generator=generator,
        transform=transform,
    )


def make_update(loss, optimizer: torch.optim.Optimizer, max_grad_norm: float, compile: bool = False):
    """``update(sample) -> (loss, grad_norm)``: one gradient step on a sampled batch.

    loss forward (which writes "td_error" into ``sample`` for the priorities), backward, gradient
    norm clipping, optimizer step. Both returned values stay tensors on the loss's device, so an
    update needs no host sync. ``compile=True`` wraps the whole step in ``torch.compile`` (tested on
    CPU against the eager step in tests/test_scale.py; the first call compiles, tens of seconds).
    The soft target update stays outside (``SoftUpdate.step``).
    """
    params = list(loss.parameters())

    def update(sample):
        total = loss(sample)["loss"]
        optimizer.zero_grad()
        total.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
        optimizer.step()
        return total.detach(), grad_norm

    return torch.compile(update) if compile else update


def make_optimizer(name: str, params, lr: float, **kwargs: Any) -> torch.optim.Optimizer:
    if name == "adam":
        return torch.optim.Adam(params, lr=lr, **kwargs)
    if name == "sgd":  # the paper's optimiser
        return torch.optim.SGD(params, lr=lr, **kwargs)
    raise ValueError(f"unknown optimizer {name!r}; available: ['adam', 'sgd']")


def _flat(td) -> dict[str, torch.Tensor]:
    return {"/".join(k) if isinstance(k, tuple) else k: v.clone() for k, v in td.items(True, True)}


def collector_state(collector, env) -> dict[str, Any]:
    """What a single-process ``Collector`` over ``env`` (a TransformedEnv of UAVNavigationEnv) needs
    to continue exactly: its state dict, the env's simulation state, last outputs and RNG, and the
    collector's carrier TensorDict (the observation the next step acts on)."""
    base = env.base_env
    return {
        "collector": dict(collector.state_dict()),
        "env_state": {k: v.clone() for k, v in base._state.items()},
        "env_obs": {k: v.clone() for k, v in base._obs.items()},
        "env_rng": base._generator.get_state(),
        "carrier": _flat(collector._carrier),
    }


def restore_collector_state(collector, env, saved: dict[str, Any]) -> None:
    """Inverse of ``collector_state`` on a freshly built collector and env of the same run."""
    collector.load_state_dict(saved["collector"])
    base = env.base_env
    base._generator.set_state(saved["env_rng"])
    base._state = dict(saved["env_state"])
    base._obs = dict(saved["env_obs"])
    for key, value in saved["carrier"].items():
        if not key.startswith("collector/"):
            collector._carrier.set(tuple(key.split("/")), value)

"""The evaluation harness: one greedy episode per seed, the metrics of docs/design.md, 95 % CIs.

``evaluate_policy(policy, config, seeds)`` is the one entry point that the evaluation recipe and the
training loop's periodic / final evaluation share. Each seed is run in its own single-scenario
environment seeded with that seed (and the policy reseeded with it when it has ``set_seed``), so a
seed's scenario (start jitter, fading, policy randomness) does not depend on which other seeds are
evaluated with it or in which order.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv

METRICS = (
    "coverage_score",
    "fairness",
    "mean_sinr_db",
    "episode_reward",
    "crash_rate",
    "energy_m",
    "convergence_time_s",
    "convergence_steps",
)
"""Per-episode metrics returned by :func:`evaluate_policy`, in report order."""

METRIC_LABELS = {
    "coverage_score": "coverage score (mean F_m / T)",
    "fairness": "Jain fairness over r_m",
    "mean_sinr_db": "mean SINR (dB)",
    "episode_reward": "episode team reward",
    "crash_rate": "crashes per UAV-step",
    "energy_m": "distance flown per UAV (m)",
    "convergence_time_s": "convergence time (s)",
    "convergence_steps": "convergence time (steps)",
}


def convergence_step(coverage: Sequence[float] | torch.Tensor, tolerance: float = 0.02, tail: float = 0.1) -> int:
    """First slot from which the covered fraction stays within ``tolerance`` of its final level.

    coverage: the instantaneous covered fraction per slot, ``coverage[0]`` at the reset and
    ``coverage[t]`` after t decisions (length T + 1). The final level is the mean over the last
    ``ceil(tail * T)`` slots (at least one). Returns the smallest t in [0, T] such that
    ``abs(coverage[s] - final) <= tolerance`` for every s >= t (docs/design.md, metrics). When even the
    last slot lies outside the band (the curve is still moving at the end), T is returned: "not
    settled within the episode".
    """
    c = torch.as_tensor(coverage, dtype=torch.float64).flatten()
    if c.numel() < 2:
        raise ValueError(f"coverage has {c.numel()} slot(s): need the reset slot and at least one step")
    steps = c.numel() - 1
    n_tail = max(1, math.ceil(tail * steps))
    final = c[-n_tail:].mean()
    outside = (c - final).abs() > tolerance + 1e-12
    if not bool(outside.any()):
        return 0
    last_outside = int(torch.nonzero(outside).max())
    return min(last_outside + 1, steps)


def t_quantile(p: float, dof: int) -> float:
    """Quantile of Student's t distribution with ``dof`` degrees of freedom (no SciPy needed).

    Bisection on the CDF, which is 1/2 plus Simpson's rule on the density over [0, x].
    Accurate to ~1e-7 for the confidence levels used here.
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"p={p}: must lie in (0, 1)")
    if dof < 1:
        raise ValueError(f"dof={dof}: must be >= 1")
    if p < 0.5:
        return -t_quantile(1.0 - p, dof)
    nu = float(dof)
    log_norm = math.lgamma((nu + 1) / 2) - math.lgamma(nu / 2) - 0.5 * math.log(nu * math.pi)

    def cdf(x: float) -> float:
        n = 4000  # even number of Simpson intervals
        xs = torch.linspace(0.0, x, n + 1, dtype=torch.float64)
        pdf = torch.exp(log_norm - (nu + 1) / 2 * torch.log1p(xs * xs / nu))
        w = torch.ones(n + 1, dtype=torch.float64)
        w[1:-1:2], w[2:-1:2] = 4.0, 2.0
        return 0.5 + float((w * pdf).sum()) * (x / n) / 3.0

    low, high = 0.0, 1.0
    while cdf(high) < p:
        high *= 2.0
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if cdf(mid) < p else (low, mid)
    return 0.5 * (low + high)


def mean_ci(values: Sequence[float], level: float = 0.95) -> dict[str, float]:
    """Mean and two-sided t confidence interval: mean +- t_{(1+level)/2, n-1} * s / sqrt(n).

    s is the sample standard deviation (n - 1 in the denominator). With one value the interval
    is undefined and reported as NaN.
    """
    x = [float(v) for v in values]
    n = len(x)
    if n == 0:
        raise ValueError("mean_ci needs at least one value")
    mean = sum(x) / n
    if n == 1:
        return {"mean": mean, "std": float("nan"), "half_width": float("nan"), "ci_low": float("nan"),
                "ci_high": float("nan"), "n": 1}
    std = math.sqrt(sum((v - mean) ** 2 for v in x) / (n - 1))
    half = t_quantile(0.5 + level / 2.0, n - 1) * std / math.sqrt(n)
    return {"mean": mean, "std": std, "half_width": half, "ci_low": mean - half, "ci_high": mean + half, "n": n}


NON_NEGATIVE = ("coverage_score", "fairness", "crash_rate", "energy_m", "convergence_time_s", "convergence_steps")
"""The metrics that cannot be negative: their intervals are clipped at 0 (``summarize``)."""


def clipped_at_zero(stats: dict[str, float]) -> dict[str, float]:
    """A mean_ci whose ci_low is raised to 0 when it lies below (a non-negative quantity); the
    result says so in ``"clipped": True``. half_width keeps the t interval's half width."""
    low = stats["ci_low"]
    if not math.isfinite(low) or low >= 0.0:
        return {**stats, "clipped": False}
    return {**stats, "ci_low": 0.0, "clipped": True}


def summarize(per_seed: dict[str, Sequence[float]], level: float = 0.95,
              non_negative: Sequence[str] = NON_NEGATIVE) -> dict[str, dict[str, float]]:
    """mean_ci for every metric of a ``{metric: per-seed values}`` mapping, the intervals of the
    ``non_negative`` metrics clipped at 0 (``clipped_at_zero``)."""
    out = {name: mean_ci(values, level) for name, values in per_seed.items()}
    return {name: clipped_at_zero(s) if name in non_negative else s for name, s in out.items()}


@torch.no_grad()
def run_episode(policy: TensorDictModuleBase, env: UAVNavigationEnv) -> dict[str, torch.Tensor]:
    """One full episode of ``env.config.episode_steps`` greedy steps on every scenario of ``env``.

    Returns per-scenario tensors [B] of the metrics in METRICS plus ``coverage_curve`` [B, T + 1]
    (the instantaneous covered fraction, slot 0 the reset) and ``positions_m`` [T + 1, B, K, 2].
    """
    c = env.config
    steps = c.episode_steps
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td: TensorDictBase = env.reset()
        coverage = [td["coverage"][:, 0]]
        positions = [td["agents", "position_m"]]
        reward = torch.zeros(env.num_envs, device=env.device)
        crashes = torch.zeros(env.num_envs, device=env.device)
        sinr_db = torch.zeros(env.num_envs, device=env.device)
        for _ in range(steps):
            td = policy(td)
            nxt = env.step(td)["next"]
            coverage.append(nxt["coverage"][:, 0])
            positions.append(nxt["agents", "position_m"])
            reward += nxt["reward"][:, 0]
            crashes += nxt["agents", "crashed"].float().sum(-1)
            sinr_db += nxt["agents", "sinr_db"].mean(-1)
            td = nxt
    curve = torch.stack(coverage, -1)
    conv = torch.tensor([convergence_step(row) for row in curve.cpu()], dtype=torch.float32)
    return {
        "coverage_score": td["coverage_score"][:, 0],
        "fairness": td["fairness"][:, 0],
        "mean_sinr_db": sinr_db / steps,
        "episode_reward": reward,
        "crash_rate": crashes / (steps * c.num_uavs),
        "energy_m": td["agents", "distance_m"].mean(-1),
        "convergence_time_s": conv * c.decision_interval_s,
        "convergence_steps": conv,
        "coverage_curve": curve,
        "positions_m": torch.stack(positions, 0),
    }


def seeded_episode(policy: TensorDictModuleBase, env: UAVNavigationEnv, seed: int) -> dict[str, torch.Tensor]:
    """``run_episode`` from ``seed``: the env and (when it has ``set_seed``) the policy are reseeded
    with it first, so that every driver (evaluate, render, figures) plays the same episode of a seed."""
    env.set_seed(int(seed))
    if hasattr(policy, "set_seed"):
        policy.set_seed(int(seed))
    return run_episode(policy, env)


def evaluate_policy(
    policy: TensorDictModuleBase,
    config: UAVEnvConfig,
    seeds: Sequence[int],
    device: torch.device | str = "cpu",
    *,
    level: float = 0.95,
    on_episode: Callable[[int, dict[str, float]], None] | None = None,
) -> dict[str, Any]:
    """Run one full greedy episode per seed and report the metrics of docs/design.md.

    policy: any TensorDictModuleBase that reads the env's TensorDict and writes
    ``("agents", "action")`` (a baseline from ``uav_torchrl.baselines.make_baseline`` or a trained
    policy from ``load_policy``: a DQN, the navigator, the team navigator); it must accept a batch
    of one scenario. It runs under
    ``ExplorationType.DETERMINISTIC`` and ``torch.no_grad``; if it has ``set_seed(seed)`` that
    is called before each episode, and ``bind_env(env)`` once with the env it flies. Each seed gets
    its own environment ``UAVNavigationEnv(config, num_envs=1, seed=seed)``, so a seed's scenario is
    the same however many seeds are evaluated.

    Returns ``{"seeds": [...], "per_seed": {metric: [value per seed]}, "mean": {metric: mean},
    "summary": {metric: {mean, std, half_width, ci_low, ci_high, n}}}``; the metrics are METRICS:
    coverage_score (mean over zones of F_m / T at the episode end), fairness (Jain over r_m),
    mean_sinr_db (mean over UAVs and slots), episode_reward (sum over slots of the team reward),
    crash_rate (crashes per UAV-step), energy_m (metres flown per UAV), convergence_time_s and
    convergence_steps (see :func:`convergence_step`). ``on_episode(seed, metrics)`` is called after
    each episode (for progress bars).
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("evaluate_policy needs at least one seed")
    env = UAVNavigationEnv(config, num_envs=1, device=device, seed=seeds[0])
    if hasattr(policy, "bind_env"):  # a policy that holds per-env data (the team navigator's goal grid)
        policy.bind_env(env)
    per_seed: dict[str, list[float]] = {name: [] for name in METRICS}
    for seed in seeds:
        result = seeded_episode(policy, env, seed)
        values = {name: float(result[name][0]) for name in METRICS}
        for name in METRICS:
            per_seed[name].append(values[name])
        if on_episode is not None:
            on_episode(seed, values)
    summary = summarize(per_seed, level) if len(seeds) > 1 else {n: mean_ci(v) for n, v in per_seed.items()}
    return {
        "seeds": seeds,
        "per_seed": per_seed,
        "mean": {name: summary[name]["mean"] for name in METRICS},
        "summary": summary,
    }


POLICY_INPUTS = {
    "dqn": ("observation", "view_size", "view_cell_m", "coarse_view_size", "coarse_cell_m", "num_actions"),
    "team": (),  # goals turned into moves inside the policy: it flies any discrete-action env as it is
    "drl_ec3": ("action_mode", "state"),
}
"""The env fields a learned policy's network reads or writes (its observation, views, state,
actions): evaluated as it was trained unless the command line sets them."""


def policy_config(config: UAVEnvConfig, trained: dict[str, Any], fields: Sequence[str],
                  explicit: set[str] = frozenset()) -> UAVEnvConfig:
    """``config`` with the checkpoint's (``trained``, its env config) values of ``fields``, except the
    fields in ``explicit`` (set on the command line: kept, and a real mismatch is refused when the
    policy loads)."""
    return config.replace(**{k: trained[k] for k in fields if k in trained and k not in explicit})


def interval_text(stats: dict[str, float], digits: int = 3) -> str:
    """``"0.341 ± 0.012"`` (mean ± half width of a mean_ci), ``"0.004 (0 to 0.010)"`` when the interval
    was clipped at 0, or ``"0.341 (n = 1)"`` when there is no interval."""
    if stats.get("n", 0) < 2 or not math.isfinite(stats["half_width"]):
        return f"{stats['mean']:.{digits}f} (n = {stats.get('n', 1)})"
    if stats.get("clipped"):
        return f"{stats['mean']:.{digits}f} (0 to {stats['ci_high']:.{digits}f})"
    return f"{stats['mean']:.{digits}f} ± {stats['half_width']:.{digits}f}"


def checkpoint_kind(ckpt: dict[str, Any]) -> str:
    """What a training checkpoint (``load_checkpoint``'s dict) holds, as evaluate names it: ``"team"``
    (the team navigator: model_cfg name "team"), ``"drl_ec3"`` (DDPG: algorithm "drl_ec3") or
    ``"dqn"`` (a Q-network: the paper's DQN, the navigator, a plug-in)."""
    if ckpt.get("algorithm") == "drl_ec3":
        return "drl_ec3"
    return "team" if (ckpt.get("model_cfg") or {}).get("name") == "team" else "dqn"


@contextlib.contextmanager
def solver_log(path: str | os.PathLike) -> Iterator[None]:
    """Within it, what C code writes to the process's stdout (HiGHS's solver log) is appended to
    ``path``; Python's ``print`` still reaches the screen."""
    try:
        python_on_fd1 = sys.stdout.fileno() == 1
    except (AttributeError, OSError, ValueError):  # pytest's capture, a StringIO: not the process's stdout
        python_on_fd1 = False
    sys.stdout.flush()
    saved = os.dup(1)
    python_stdout = sys.stdout
    screen = open(os.dup(saved), "w", buffering=1) if python_on_fd1 else None
    with open(path, "a") as log:
        os.dup2(log.fileno(), 1)
        if screen is not None:
            sys.stdout = screen
        try:
            yield
        finally:
            _flush_c_stdio()
            sys.stdout = python_stdout
            os.dup2(saved, 1)
            os.close(saved)
            if screen is not None:
                screen.close()


def _flush_c_stdio() -> None:
    """fflush(NULL): C's buffered stdout is written while it still points at the log."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to ask (not on Linux / macOS)
        pass

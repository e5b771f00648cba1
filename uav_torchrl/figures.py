"""Shared helpers of the figure recipes (recipes/fig*.py, recipes/ablation_losses.py).

What every figure recipe does the same way lives here:

- ``resolve(cfg)``: ``quick=true`` merges the recipe's ``quick_profile`` block over its config
  (tiny budgets, few points, one seed) except where the command line set a value (command-line
  values win; a quick ``*.overrides`` list is put before the command line's), and prints what it
  changed; ``num_threads`` sets ``torch.set_num_threads``; ``env`` keeps only the fields set.
- ``replicates(cfg)``: one replicate per seed. Replicate i trains (or reuses) DQN number i and
  evaluates every policy on the held-out episode seeds of replicate i, so the 95 % band of a
  figure is over independent replicates of the whole pipeline (training and evaluation).
- ``dqn_checkpoints`` / ``navigator_checkpoints`` / ``ddpg_checkpoints``: checkpoints given on the
  command line are used as they are (cycled if fewer than the seeds); otherwise the paper DQN or
  the navigator (recipes/dqn_train.py's ``train``, ``model=navigator``; the navigator's drawn
  policy is the one its run selected, ``selected_policy``) or DRL-EC3
  (``uav_torchrl.ddpg.train.train``) is trained into a cache folder keyed by
  a hash of its resolved training config; a cached run is reused when its saved config agrees on
  every setting both configs have (so a field the training code adds later with a default does
  not invalidate it), and figures that need the same DQN train it once.
- ``learned_policies`` / ``policy_for``: the learned policies of a figure (``Learned``) and any
  method's policy with the env config it is evaluated in (the navigator in its egocentric
  observation, DRL-EC3 in its continuous mode).
- ``apply_style`` / ``SERIES`` / ``plot_band``: mean lines with 95 % t bands, one colour, marker
  and line style per method (Okabe-Ito palette, distinguishable in greyscale print).
- ``write_outputs``: ``<name>.png``, ``<name>.csv`` (the plotted numbers) and ``<name>.json``
  (resolved config, seeds, checkpoints, package versions, wall time, recipe summary).
"""

from __future__ import annotations

import csv
import fcntl
import hashlib
import json
import math
import os
import platform
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.evaluation import evaluate_policy, mean_ci
from uav_torchrl.training.hydra_configs import register_configs

register_configs()  # _env_fields_unset: the figure recipes' env node (env.<field>=... without +)

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")
ZONE_UNIT = "zone widths"

# ------------------------------------------------------------------ config


def command_line_overrides() -> list[str]:
    """The Hydra overrides of this run's command line ([] outside a Hydra app)."""
    from hydra.core.hydra_config import HydraConfig

    return list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []


def resolve(cfg: DictConfig, overrides: Sequence[str] | None = None, log=print) -> DictConfig:
    """The recipe config, with ``quick_profile`` merged over it when ``quick=true``.

    ``overrides``: the command line's Hydra overrides (default: this Hydra run's). A value given
    there wins over the quick profile; a profile list named ``overrides`` (training overrides)
    goes before the command line's list. What quick=true changed is printed in one line.
    Also sets ``torch.set_num_threads(num_threads)`` and drops the unset (null) env fields.
    """
    overrides = command_line_overrides() if overrides is None else list(overrides)
    given = {o.lstrip("~+").split("=", 1)[0] for o in overrides}
    cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    cfg.env = {k: v for k, v in (cfg.get("env") or {}).items() if v is not None}
    if cfg.get("quick"):
        changed, kept = [], []
        for key, value in _leaves(OmegaConf.to_container(cfg.get("quick_profile") or {})).items():
            ours = OmegaConf.select(cfg, key)
            if any(key == g or key.startswith(g + ".") for g in given):
                if key.endswith("overrides") and isinstance(value, list):  # quick's budget, then the user's
                    value = [*value, *(ours or [])]
                else:
                    kept.append(f"{key}={ours}")
                    continue
            if ours != value:
                OmegaConf.update(cfg, key, value, merge=False, force_add=True)
                changed.append(f"{key}={value}")
        log(f"quick=true set {', '.join(changed) or 'nothing'}"
            + (f"; kept from the command line: {', '.join(kept)}" if kept else ""))
    torch.set_num_threads(int(cfg.get("num_threads", 1)))
    if int(cfg.seeds) < 1:
        raise ValueError(f"seeds={cfg.seeds}: must be >= 1")
    return cfg


def replicates(cfg: DictConfig) -> list[dict[str, Any]]:
    """[{"index": i, "train_seed": s_i, "eval_seeds": [...]}] for i < cfg.seeds.

    Training seeds are ``train_seed_offset + i``; evaluation seeds ``eval_seed_offset + 1000 i + j``
    for j < ``episodes_per_seed``, disjoint from the training seeds and from the training loop's
    own held-out seeds (100000+ and 200000+).
    """
    n, per = int(cfg.seeds), int(cfg.get("episodes_per_seed", 1))
    t0, e0 = int(cfg.get("train_seed_offset", 0)), int(cfg.get("eval_seed_offset", 300000))
    return [{"index": i, "train_seed": t0 + i, "eval_seeds": [e0 + 1000 * i + j for j in range(per)]} for i in range(n)]


def env_overrides(env: Mapping[str, Any] | None) -> list[str]:
    """Hydra override strings ``env.<field>=<value>`` for UAVEnvConfig fields."""
    out = []
    for key, value in dict(env or {}).items():
        out.append(f"env.{key}={json.dumps(value) if isinstance(value, str) else value}")
    return out


def base_env_config(cfg: DictConfig, checkpoint: str | None = None) -> UAVEnvConfig:
    """The env the figure evaluates in: the DQN checkpoint's env when there is one, else ``paper(**cfg.env)``."""
    if checkpoint:
        from uav_torchrl.training import load_checkpoint

        return UAVEnvConfig(**load_checkpoint(checkpoint)["env_config"])
    return UAVEnvConfig.paper(**OmegaConf.to_container(cfg.get("env") or {}, resolve=True))


# ------------------------------------------------------------------ checkpoints (given or trained once)


def _compose(config_name: str, overrides: Sequence[str]) -> DictConfig:
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from uav_torchrl.training import register_configs

    register_configs()
    # compose inside a recipe that runs under @hydra.main: use a private Hydra instance
    saved = None
    gh = GlobalHydra.instance()
    if gh.is_initialized():
        saved = gh.hydra
        gh.clear()
    try:
        with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
            cfg = compose(config_name, overrides=list(overrides))
    finally:
        if saved is not None:
            GlobalHydra.instance().clear()
            GlobalHydra.instance().initialize(saved)
    return OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))


def _key(cfg: DictConfig) -> str:
    text = json.dumps(OmegaConf.to_container(cfg, resolve=True), sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def _leaves(tree: Any, prefix: str = "") -> dict[str, Any]:
    """{"a.b.c": value} for every leaf of a nested mapping (an empty mapping has none); used by
    ``resolve`` (the quick profile) and ``cached_run`` (config comparison)."""
    if isinstance(tree, Mapping):
        out: dict[str, Any] = {}
        for k, v in tree.items():
            out.update(_leaves(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: tree}


def cached_run(run_dir: str, cfg: DictConfig, log=print) -> bool:
    """True when run_dir holds a finished run whose resolved config agrees with ``cfg``.

    Only the settings both configs have are compared, so a field that the training code added
    later (with a default) does not invalidate the cache; a changed value does (the run is redone).
    """
    ckpt, metrics = os.path.join(run_dir, "checkpoint.pt"), os.path.join(run_dir, "metrics.json")
    saved_path = os.path.join(run_dir, "config.yaml")
    if not (os.path.isfile(ckpt) and os.path.isfile(metrics) and os.path.isfile(saved_path)):
        return False
    saved = _leaves(OmegaConf.to_container(OmegaConf.load(saved_path), resolve=True))
    now = _leaves(OmegaConf.to_container(cfg, resolve=True))
    diff = [k for k in set(saved) & set(now) if saved[k] != now[k] and not k.startswith("logger.")]
    if diff:
        log(f"cached run {run_dir} has other settings ({', '.join(sorted(diff)[:4])}): training again")
        return False
    return True


def find_cached(cache_dir: str, prefix: str, cfg: DictConfig, log=print) -> str | None:
    """The run folder for ``cfg``: ``<prefix>_<hash of cfg>`` if finished, else any finished cached run
    that agrees with ``cfg`` on every setting both configs have (see ``cached_run``); None if none."""
    own = os.path.join(cache_dir, f"{prefix}_{_key(cfg)}")
    if cached_run(own, cfg, log):
        return own
    for other in sorted(Path(cache_dir).glob(f"{prefix}_*")) if os.path.isdir(cache_dir) else []:
        if other.is_dir() and str(other) != own and cached_run(str(other), cfg, lambda *_: None):
            return str(other)
    return None


def _as_list(value: Any) -> list[str]:
    if value is None:
        return []
    if isinstance(value, str):
        return [value] if value else []
    return [str(v) for v in value]


def train_dqn(overrides: Sequence[str], seed: int, cache_dir: str, log=print) -> str:
    """Train the DQN of ``configs/dqn_train.yaml`` + overrides with ``seed``, or reuse the cached run.

    The run folder is ``<cache_dir>/dqn_<hash of the resolved training config>``; a folder with
    metrics.json and checkpoint.pt is reused. Returns the checkpoint path.
    """
    from uav_torchrl.training import train

    return _train_cached("dqn", "dqn_train", train, overrides, seed, cache_dir, log,
                         lambda cfg: f"{cfg.collector.total_frames} frames, {' '.join(overrides)}")


def _train_cached(kind, config_name, train, overrides, seed, cache_dir, log, describe=None) -> str:
    """Train ``configs/<config_name>.yaml`` + overrides with ``seed`` into
    ``<cache_dir>/<kind>_<hash>``, or reuse a cached run that agrees; the checkpoint path."""
    cfg = _compose(config_name, ["logger=none", *overrides, f"seed={seed}"])
    own = os.path.join(cache_dir, f"{kind}_{_key(cfg)}")
    label = {"dqn": "DQN", "ddpg": "DRL-EC3"}[kind]
    os.makedirs(cache_dir, exist_ok=True)
    # recipes run in parallel (make -j2 figures) wait here for one another instead of training twice
    with open(f"{own}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        found = find_cached(cache_dir, kind, cfg, log)
        if found:
            log(f"reusing {label} {found} (seed {seed})")
            return os.path.join(found, "checkpoint.pt")
        log(f"training {label} seed {seed} -> {own}" + (f" ({describe(cfg)})" if describe else ""))
        start = time.perf_counter()
        train(cfg, own, progress=False)
        log(f"  trained in {time.perf_counter() - start:.0f} s")
    return os.path.join(own, "checkpoint.pt")


def dqn_checkpoints(given: Any, overrides: Sequence[str], reps: list[dict], cache_dir: str, log=print) -> list[str]:
    """One DQN checkpoint per replicate: the given ones (cycled) or trained / reused from the cache."""
    paths = _as_list(given)
    if paths:
        for p in paths:
            if not os.path.exists(p):
                raise ValueError(f"checkpoint {p!r} does not exist")
        return [paths[r["index"] % len(paths)] for r in reps]
    return [train_dqn(overrides, r["train_seed"], cache_dir, log) for r in reps]


def train_ddpg(overrides: Sequence[str], seed: int, cache_dir: str, log=print) -> str:
    """Train DRL-EC3 (configs/ddpg_ec3_train.yaml + overrides) or reuse the cached run; the checkpoint path."""
    from uav_torchrl.ddpg.train import train

    return _train_cached("ddpg", "ddpg_ec3_train", train, overrides, seed, cache_dir, log)


def ddpg_checkpoints(cfg: DictConfig, env_cfg: Mapping[str, Any], reps: list[dict], cache_dir: str,
                     log=print) -> tuple[list[str] | None, str]:
    """DRL-EC3 checkpoints per replicate and a status line.

    ``checkpoints.drl_ec3=PATH`` (or a list) is used as given; else ``drl_ec3.train=true`` trains it
    on the figure's env (continuous actions, the drl_ec3 reward) within ``drl_ec3.overrides``'s
    budget; else (None, "missing: ...").
    """
    given = _as_list((cfg.get("checkpoints") or {}).get("drl_ec3"))
    if given:
        return [given[r["index"] % len(given)] for r in reps], "given checkpoint(s)"
    ec3 = cfg.get("drl_ec3") or {}
    if not ec3.get("train", False):
        return None, "missing: no checkpoints.drl_ec3 given and drl_ec3.train=false"
    try:
        import uav_torchrl.ddpg.train  # noqa: F401
    except ImportError as exc:  # pragma: no cover - the module may not exist in a partial install
        return None, f"missing: uav_torchrl.ddpg cannot be imported ({exc})"
    env_ov = [f for f in env_overrides(env_cfg) if not f.startswith(("env.action_mode=", "env.reward="))]
    # the JSAC state and reward, and the clip wall rule (a move into a wall is cut short at it)
    overrides = ["env=paper", *env_ov, "env.action_mode=continuous", "env.reward=drl_ec3", "env.state=jsac",
                 "env.wall_rule=clip", *_as_list(ec3.get("overrides"))]
    # each run's selected actor (best_policy.pt: eval.keep_best in the recipes' overrides)
    return [selected_policy(train_ddpg(overrides, r["train_seed"], cache_dir, log)) for r in reps], "trained by the recipe"


def ec3_fields(base: UAVEnvConfig, env_cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The env fields DRL-EC3 is trained with so that it shares the DQN's hall, radio and timing."""
    keep = ("num_uavs", "num_antennas", "num_bs", "area_m", "grid_size", "floorplan", "speed_kmh",
            "decision_interval_s", "episode_steps", "coverage_range_m", "start")
    fields = base.to_dict()
    return {**{k: fields[k] for k in keep}, **{k: v for k, v in dict(env_cfg).items() if k in keep}}


def load_dqn(checkpoint: str, config: UAVEnvConfig):
    from uav_torchrl.training import load_policy

    return load_policy(checkpoint, UAVNavigationEnv(config, num_envs=1, seed=0))


def ec3_config(config: UAVEnvConfig, checkpoint: str) -> UAVEnvConfig:
    """``config`` in DRL-EC3's continuous mode, with the checkpoint's state layout and wall rule."""
    from uav_torchrl.training import load_checkpoint

    trained = load_checkpoint(checkpoint)["env_config"]
    return config.replace(action_mode="continuous", state=trained.get("state", "uav"),
                          wall_rule=trained.get("wall_rule", "cancel"))


NAVIGATOR_INPUTS = ("observation", "view_size", "view_cell_m", "coarse_view_size", "coarse_cell_m")


def navigator_config(config: UAVEnvConfig, checkpoint: str) -> UAVEnvConfig:
    """``config`` with the navigator checkpoint's observation and view geometry (its inputs); the
    hall, radio, timing, take-off and reward stay the figure's."""
    from uav_torchrl.training import load_checkpoint

    trained = load_checkpoint(checkpoint)["env_config"]
    return config.replace(**{k: trained[k] for k in NAVIGATOR_INPUTS if k in trained})


def load_ddpg(checkpoint: str, config: UAVEnvConfig):
    from uav_torchrl.ddpg import load_drl_ec3_policy

    return load_drl_ec3_policy(checkpoint, UAVNavigationEnv(ec3_config(config, checkpoint), num_envs=1, seed=0))


def history(checkpoint: str) -> dict[str, list]:
    """The training history stored in a checkpoint ({"train": [...], "eval": [...]})."""
    from uav_torchrl.training import load_checkpoint

    return load_checkpoint(checkpoint).get("history", {"train": [], "eval": []})


# ------------------------------------------------------------------ evaluation


def evaluate(policy, config: UAVEnvConfig, seeds: Sequence[int]) -> dict[str, float]:
    """Mean over ``seeds`` (one greedy episode each, the evaluation harness) of every metric."""
    result = evaluate_policy(policy, config, list(seeds))
    return dict(result["mean"])


def band(values: Iterable[float]) -> dict[str, float]:
    """Mean and 95 % t interval over replicates; with one replicate the band collapses to the mean."""
    v = [float(x) for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    if not v:
        return {"mean": float("nan"), "ci_low": float("nan"), "ci_high": float("nan"), "n": 0}
    s = mean_ci(v)
    low, high = (s["mean"], s["mean"]) if s["n"] < 2 else (s["ci_low"], s["ci_high"])
    return {"mean": s["mean"], "ci_low": low, "ci_high": high, "n": s["n"]}


def roughness(y: Sequence[float]) -> float:
    """Mean absolute second difference of a curve: 0 for a straight line, large for a zig-zag."""
    y = [float(v) for v in y]
    if len(y) < 3:
        return 0.0
    return sum(abs(y[i + 1] - 2 * y[i] + y[i - 1]) for i in range(1, len(y) - 1)) / (len(y) - 2)


def monotone_violations(y: Sequence[float], increasing: bool = True, tol: float = 0.0) -> int:
    """Number of adjacent pairs that go the wrong way by more than ``tol``."""
    sign = 1.0 if increasing else -1.0
    return sum(1 for a, b in zip(y, y[1:]) if sign * (b - a) < -tol)


# ------------------------------------------------------------------ plotting

# Okabe-Ito colours, plus a marker and a line style each, so the lines stay apart in greyscale.
PALETTE = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#7F7F7F", "#882255",
           "#332288"]
MARKERS = ["o", "s", "^", "D", "v", "P", "X", "*", "h", "<"]
LINESTYLES = ["-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1)), (0, (1, 1)), "-", "-", "-"]
SERIES = {
    "dqn": ("DQN (paper network)", 0), "drl_ec3": ("DRL-EC3 / DRL-JSAC (DDPG)", 1), "frontier": ("frontier (TF-UAV stand-in)", 2),
    "evolutionary": ("evolutionary (breeder GA)", 3), "lloyd": ("Lloyd / Voronoi", 4), "greedy": ("greedy SINR ascent", 5),
    "random": ("random", 7), "upper_bound": ("static greedy placement (ignores flight)", 6),
    "flight_bound": ("flight-aware upper bound (LP)", 6), "milp": ("MILP planner", 8),
    "navigator": ("navigator (ours)", 9),
}


def series_style(name: str, index: int | None = None) -> dict[str, Any]:
    label, i = SERIES.get(name, (name, index if index is not None else 0))
    if index is not None and name not in SERIES:
        i = index
    return {"label": label, "color": PALETTE[i % len(PALETTE)], "marker": MARKERS[i % len(MARKERS)],
            "linestyle": LINESTYLES[i % len(LINESTYLES)]}


def apply_style() -> Any:
    """matplotlib (Agg) with print-readable defaults; returns pyplot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({
        "font.size": 10, "axes.labelsize": 10, "axes.titlesize": 10, "legend.fontsize": 8,
        "xtick.labelsize": 9, "ytick.labelsize": 9, "lines.linewidth": 1.8, "lines.markersize": 5,
        "axes.grid": True, "grid.alpha": 0.3, "savefig.dpi": 110, "figure.dpi": 110,
        "axes.spines.top": False, "axes.spines.right": False,
    })
    return plt


def plot_band(ax, x: Sequence[float], stats: Sequence[Mapping[str, float]], style: Mapping[str, Any],
              band_alpha: float = 0.18, markevery: int | None = None) -> None:
    """Mean line with a shaded 95 % band (ci_low, ci_high) in the same colour."""
    mean = [s["mean"] for s in stats]
    ax.plot(x, mean, label=style["label"], color=style["color"], marker=style.get("marker"),
            linestyle=style.get("linestyle", "-"), markevery=markevery)
    low, high = [s["ci_low"] for s in stats], [s["ci_high"] for s in stats]
    if any(lo != hi for lo, hi in zip(low, high)):
        ax.fill_between(x, low, high, color=style["color"], alpha=band_alpha, linewidth=0)


def band_note(n: int) -> str:
    return f"mean over {n} seeds, shaded: 95 % t interval" if n > 1 else "1 seed (no interval)"


# ------------------------------------------------------------------ outputs


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("uav_torchrl", "torch", "torchrl", "tensordict", "hydra-core", "omegaconf", "matplotlib", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> None:
    if columns is None:
        columns = []
        for row in rows:
            columns += [k for k in row if k not in columns]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})


def write_outputs(run_dir: str | Path, name: str, fig, rows: Sequence[Mapping[str, Any]], cfg: DictConfig,
                  reps: list[dict], start_time: float, columns: Sequence[str] | None = None,
                  **extra: Any) -> dict[str, str]:
    """Write <name>.png, <name>.csv and <name>.json into run_dir; returns their paths."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    png, csv_path, js = run_dir / f"{name}.png", run_dir / f"{name}.csv", run_dir / f"{name}.json"
    fig.savefig(png, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    write_csv(csv_path, rows, columns)
    import sys

    report = {
        "recipe": name,
        "quick": bool(cfg.get("quick", False)),
        "config": OmegaConf.to_container(cfg, resolve=True),
        "seeds": reps,
        "versions": versions(),
        "wall_time_s": time.perf_counter() - start_time,
        "num_threads": torch.get_num_threads(),
        "command": " ".join(sys.argv),
        **extra,
    }
    js.write_text(json.dumps(report, indent=2, default=_json_default))
    return {"png": str(png), "csv": str(csv_path), "json": str(js)}


def _json_default(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.tolist()
    if isinstance(obj, UAVEnvConfig):
        return obj.to_dict()
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def run_dir_of_hydra() -> str:
    from hydra.core.hydra_config import HydraConfig

    return HydraConfig.get().runtime.output_dir


# ------------------------------------------------------------------ sampling-duration sweeps (Figs. 3a-c)


def at_sampling(config: UAVEnvConfig, dt_s: float, horizon_s: float, **fields: Any) -> UAVEnvConfig:
    """The env with decision interval ``dt_s`` over a fixed simulated horizon (``horizon_s / dt_s`` decisions).

    Our reading of the paper's "sampling duration": the time between two decisions. The speed is
    fixed, so a decision moves a UAV ``speed * dt_s`` metres; the horizon in seconds is the same for
    every dt so that convergence times in seconds compare like with like.
    """
    steps = max(1, int(round(horizon_s / dt_s)))
    return config.replace(decision_interval_s=float(dt_s), episode_steps=steps, **fields)


def sampling_sweep(make_policy, base: UAVEnvConfig, dts: Sequence[float], horizon_s: float,
                   reps: list[dict], log=print, label: str = "", **fields: Any) -> list[list[dict[str, float]]]:
    """[per dt][per replicate] metric means; ``make_policy(config, rep) -> (policy, eval_config)``."""
    out = []
    for dt in dts:
        config = at_sampling(base, dt, horizon_s, **fields)
        per_rep = []
        for rep in reps:
            policy, econf = make_policy(config, rep)
            per_rep.append(evaluate(policy, econf, rep["eval_seeds"]))
        out.append(per_rep)
        b = band(v["convergence_time_s"] for v in per_rep)
        log(f"{label} dt={dt:.2f} s ({config.episode_steps} steps): convergence {b['mean']:.1f} s, "
            f"coverage {band(v['coverage_score'] for v in per_rep)['mean']:.3f}")
    return out


def sweep_rows(name: str, dts: Sequence[float], results: list[list[dict]], **extra: Any) -> tuple[list[dict], dict]:
    """CSV rows (one per dt) and the plotted stats of a sampling sweep."""
    rows, stats = [], {"convergence_time_s": [], "coverage_score": [], "convergence_steps": []}
    for dt, per_rep in zip(dts, results):
        row = {"method": name, **extra, "dt_s": float(dt)}
        for metric in stats:
            s = band(v[metric] for v in per_rep)
            stats[metric].append(s)
            prefix = {"convergence_time_s": "convergence", "coverage_score": "coverage",
                      "convergence_steps": "convergence_steps"}[metric]
            row.update({f"{prefix}_mean": s["mean"], f"{prefix}_ci_low": s["ci_low"], f"{prefix}_ci_high": s["ci_high"]})
        row["n"] = stats["convergence_time_s"][-1]["n"]
        row["per_seed_convergence_s"] = ";".join(f"{v['convergence_time_s']:.2f}" for v in per_rep)
        rows.append(row)
    return rows, stats


SWEEP_COLUMNS = ["method", "dt_s", "convergence_mean", "convergence_ci_low", "convergence_ci_high",
                 "convergence_steps_mean", "convergence_steps_ci_low", "convergence_steps_ci_high",
                 "coverage_mean", "coverage_ci_low", "coverage_ci_high", "n", "per_seed_convergence_s"]


def sweep_summary(dts: Sequence[float], stats: dict, horizon_s: float) -> dict[str, Any]:
    """Numbers behind the paper's convergence claims: trend, smoothness, settling at the largest dt."""
    conv = [s["mean"] for s in stats["convergence_time_s"]]
    return {
        "convergence_s": conv,
        "first_minus_last_s": conv[0] - conv[-1],
        "decreasing_violations": monotone_violations(conv, increasing=False, tol=0.0),
        "roughness_s": roughness(conv),
        "half_width_at_last_dt_s": (stats["convergence_time_s"][-1]["ci_high"] - stats["convergence_time_s"][-1]["ci_low"]) / 2,
        "settled_fraction_of_horizon_at_last_dt": conv[-1] / horizon_s,
        "coverage": [s["mean"] for s in stats["coverage_score"]],
    }


def plot_sweep(axes, dts: Sequence[float], stats: dict, style: Mapping[str, Any]) -> None:
    plot_band(axes[0], list(dts), stats["convergence_time_s"], style)
    plot_band(axes[1], list(dts), stats["coverage_score"], style)


def label_sweep_axes(axes, horizon_s: float, title: str, n: int) -> None:
    axes[0].axhline(horizon_s, color="0.5", ls=":", lw=1)
    axes[0].text(0.99, horizon_s, "horizon (= not settled)", ha="right", va="bottom", fontsize=7, color="0.3",
                 transform=axes[0].get_yaxis_transform())
    axes[0].set_xlabel("sampling duration (decision interval, s)")
    axes[0].set_ylabel("convergence time (s)")
    axes[0].set_ylim(bottom=0, top=horizon_s * 1.08)  # convergence times lie in [0, horizon]
    axes[0].set_title(f"{title}\n{band_note(n)}")
    axes[0].legend(loc="lower right")
    axes[1].set_xlabel("sampling duration (decision interval, s)")
    axes[1].set_ylabel("coverage score (mean $F_m/T$)")
    axes[1].set_ylim(0, min(1.0, axes[1].get_ylim()[1]))  # a t band from few seeds can overshoot [0, 1]
    axes[1].set_title("coverage score of the same episodes")


# ------------------------------------------------------------------ the recipes' shared preamble
def setup(cfg: DictConfig) -> tuple[float, str, DictConfig, list[dict], dict[str, Any]]:
    """(start time, Hydra run folder, resolved config, replicates, env overrides) of a figure recipe."""
    start = time.perf_counter()
    run_dir = run_dir_of_hydra()
    cfg = resolve(cfg)
    return start, run_dir, cfg, replicates(cfg), OmegaConf.to_container(cfg.env, resolve=True)


@dataclass
class Learned:
    """The learned policies of a figure: checkpoints per replicate (None when not drawn)."""

    policies: list[str]              # every method to draw: cfg.policies, plus drl_ec3 when it exists
    base: UAVEnvConfig               # the env the figure evaluates in (the paper DQN's)
    dqn: list[str] | None
    navigator: list[str] | None      # the selected policies (best_policy.pt when the run kept one)
    navigator_runs: list[str] | None  # their training checkpoints (history: fig2b)
    drl_ec3: list[str] | None
    drl_ec3_status: str

    def record(self) -> dict[str, Any]:
        """The checkpoints, for the figure's JSON."""
        return {"dqn_checkpoints": self.dqn, "navigator_checkpoints": self.navigator,
                "drl_ec3_checkpoints": self.drl_ec3, "drl_ec3_status": self.drl_ec3_status}


def selected_policy(checkpoint: str) -> str:
    """The policy a training run delivers: its best_policy.pt when eval.keep_best selected one
    (metrics.json "selected"), else the checkpoint itself."""
    run = os.path.dirname(checkpoint)
    metrics = os.path.join(run, "metrics.json")
    if os.path.basename(checkpoint) == "checkpoint.pt" and os.path.isfile(metrics):
        chosen = (json.loads(Path(metrics).read_text()).get("selected") or {}).get("file")
        if chosen and os.path.isfile(os.path.join(run, chosen)):
            return os.path.join(run, chosen)
    return checkpoint


def navigator_checkpoints(cfg: DictConfig, env_cfg: Mapping[str, Any], reps: list[dict], log=print
                          ) -> tuple[list[str], list[str]]:
    """(policies, training checkpoints) of the navigator per replicate: ``checkpoints.navigator``
    (a path or list, cycled) as given, else ``recipes/dqn_train.py model=navigator`` + the figure's
    env + ``navigator.overrides``, trained once per seed into the cache (its selected policy)."""
    given = _as_list((cfg.get("checkpoints") or {}).get("navigator"))
    if given:
        paths = dqn_checkpoints(given, [], reps, cfg.cache_dir)
        return paths, paths
    nav = cfg.get("navigator") or {}
    overrides = ["model=navigator", *env_overrides(env_cfg), *_as_list(nav.get("overrides"))]
    runs = [train_dqn(overrides, r["train_seed"], cfg.cache_dir, log) for r in reps]
    return [selected_policy(p) for p in runs], runs


def learned_policies(cfg: DictConfig, env_cfg: Mapping[str, Any], reps: list[dict], log=print) -> Learned:
    """The learned policies of a figure that compares them with the baselines: the paper DQN and
    the navigator when ``cfg.policies`` names them, DRL-EC3 (added to the policies) when its
    checkpoints exist (given or trained)."""
    policies = list(cfg.policies)
    overrides = env_overrides(env_cfg) + [str(o) for o in cfg.dqn.overrides]
    dqn = dqn_checkpoints(cfg.checkpoints.dqn, overrides, reps, cfg.cache_dir) if "dqn" in policies else None
    nav, nav_runs = navigator_checkpoints(cfg, env_cfg, reps, log) if "navigator" in policies else (None, None)
    base = base_env_config(cfg, dqn[0] if dqn else None)
    ec3, status = ddpg_checkpoints(cfg, ec3_fields(base, env_cfg), reps, cfg.cache_dir)
    if ec3:
        policies.append("drl_ec3")
    log(f"DRL-EC3: {status}")
    return Learned(policies, base, dqn, nav, nav_runs, ec3, status)


def policy_for(name: str, config: UAVEnvConfig, rep: Mapping[str, Any], learned: Learned,
               options: Mapping[str, Any] | None = None):
    """(policy, the env config to evaluate it in) of method ``name`` for replicate ``rep`` at ``config``:
    a learned policy of ``learned`` (in its own observation / action mode) or a baseline built with
    ``options``."""
    i = rep["index"]
    if name == "dqn":
        return load_dqn(learned.dqn[i], config), config
    if name == "navigator":
        econf = navigator_config(config, learned.navigator[i])
        return load_dqn(learned.navigator[i], econf), econf
    if name == "drl_ec3":
        return load_ddpg(learned.drl_ec3[i], config), ec3_config(config, learned.drl_ec3[i])
    from uav_torchrl.baselines import make_baseline

    env = UAVNavigationEnv(config, num_envs=1, seed=rep["eval_seeds"][0])
    return make_baseline(name, env, **dict(options or {})), config

"""Figure recipes' learned policies: checkpoints given on the command line or trained once into a
cache keyed by the training config, and each method's policy with the env config it runs in."""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.figures.config import CONFIGS, _leaves, base_env_config, env_overrides, selected_policy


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
    from uav_torchrl.training import train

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


def load_dqn(checkpoint: str, config: UAVEnvConfig, **options):
    """``load_policy`` on a one-scenario env of ``config`` (options: a team navigator's search, weights)."""
    from uav_torchrl.policies import load_policy

    return load_policy(checkpoint, UAVNavigationEnv(config, num_envs=1, seed=0), **options)


def ec3_config(config: UAVEnvConfig, checkpoint: str) -> UAVEnvConfig:
    """``config`` in DRL-EC3's continuous mode, with the checkpoint's state layout and wall rule."""
    from uav_torchrl.checkpoint import load_checkpoint

    trained = load_checkpoint(checkpoint)["env_config"]
    return config.replace(action_mode="continuous", state=trained.get("state", "uav"),
                          wall_rule=trained.get("wall_rule", "cancel"))


NAVIGATOR_INPUTS = ("observation", "view_size", "view_cell_m", "coarse_view_size", "coarse_cell_m")


def navigator_config(config: UAVEnvConfig, checkpoint: str) -> UAVEnvConfig:
    """``config`` with the navigator checkpoint's observation and view geometry (its inputs); the
    hall, radio, timing, take-off and reward stay the figure's."""
    from uav_torchrl.checkpoint import load_checkpoint

    trained = load_checkpoint(checkpoint)["env_config"]
    return config.replace(**{k: trained[k] for k in NAVIGATOR_INPUTS if k in trained})


def load_ddpg(checkpoint: str, config: UAVEnvConfig):
    from uav_torchrl.policies import load_drl_ec3_policy

    return load_drl_ec3_policy(checkpoint, UAVNavigationEnv(ec3_config(config, checkpoint), num_envs=1, seed=0))


def history(checkpoint: str) -> dict[str, list]:
    """The training history stored in a checkpoint ({"train": [...], "eval": [...]})."""
    from uav_torchrl.checkpoint import load_checkpoint

    return load_checkpoint(checkpoint).get("history", {"train": [], "eval": []})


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
    team: list[str] | None = None    # the team navigator's selected policies (model=team)
    team_runs: list[str] | None = None
    team_search: dict[str, Any] | None = None  # {"search": M, "search_options": {...}}: load_policy's

    def record(self) -> dict[str, Any]:
        """The checkpoints, for the figure's JSON."""
        return {"dqn_checkpoints": self.dqn, "navigator_checkpoints": self.navigator, "team_checkpoints": self.team,
                "drl_ec3_checkpoints": self.drl_ec3, "drl_ec3_status": self.drl_ec3_status}


def navigator_checkpoints(cfg: DictConfig, env_cfg: Mapping[str, Any], reps: list[dict], log=print
                          ) -> tuple[list[str], list[str]]:
    """(policies, training checkpoints) of the navigator per replicate: ``checkpoints.navigator``
    (a path or list, cycled) as given, else ``recipes/dqn_train.py model=navigator`` + the figure's
    env + ``navigator.overrides``, trained once per seed into the cache (its selected policy)."""
    return _run_checkpoints("navigator", cfg, env_cfg, reps, log)


def team_checkpoints(cfg: DictConfig, env_cfg: Mapping[str, Any], reps: list[dict], log=print
                     ) -> tuple[list[str], list[str]]:
    """(policies, training checkpoints) of the team navigator per replicate, as ``navigator_checkpoints``
    with ``model=team`` (MAPPO over goal actions) and ``checkpoints.team`` / ``team.overrides``. A
    given run's checkpoint.pt stands for the policy that run selected (its best_policy.pt) and
    gives the training history."""
    return _run_checkpoints("team", cfg, env_cfg, reps, log)


def _run_checkpoints(method: str, cfg: DictConfig, env_cfg: Mapping[str, Any], reps: list[dict], log=print
                     ) -> tuple[list[str], list[str]]:
    given = _as_list((cfg.get("checkpoints") or {}).get(method))
    if given:
        runs = dqn_checkpoints(given, [], reps, cfg.cache_dir)
        return [selected_policy(p) for p in runs], runs
    overrides = [f"model={method}", *env_overrides(env_cfg), *_as_list((cfg.get(method) or {}).get("overrides"))]
    runs = [train_dqn(overrides, r["train_seed"], cfg.cache_dir, log) for r in reps]
    return [selected_policy(p) for p in runs], runs


def learned_policies(cfg: DictConfig, env_cfg: Mapping[str, Any], reps: list[dict], log=print) -> Learned:
    """The learned policies of a figure that compares them with the baselines: the paper DQN, the
    navigator and the team navigator when ``cfg.policies`` names them, DRL-EC3 (added to the
    policies) when its checkpoints exist (given or trained)."""
    policies = list(cfg.policies)
    overrides = env_overrides(env_cfg) + [str(o) for o in cfg.dqn.overrides]
    dqn = dqn_checkpoints(cfg.checkpoints.dqn, overrides, reps, cfg.cache_dir) if "dqn" in policies else None
    nav, nav_runs = navigator_checkpoints(cfg, env_cfg, reps, log) if "navigator" in policies else (None, None)
    team, team_runs = team_checkpoints(cfg, env_cfg, reps, log) if "team" in policies else (None, None)
    base = base_env_config(cfg, dqn[0] if dqn else None)
    ec3, status = ddpg_checkpoints(cfg, ec3_fields(base, env_cfg), reps, cfg.cache_dir)
    if ec3:
        policies.append("drl_ec3")
    log(f"DRL-EC3: {status}")
    team_cfg = cfg.get("team") or {}
    search = {"search": int(team_cfg.get("search", 1)), "search_options": team_cfg.get("search_options")}
    return Learned(policies, base, dqn, nav, nav_runs, ec3, status, team, team_runs,
                   OmegaConf.to_container(OmegaConf.create(search), resolve=True))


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
    if name == "team":  # goals turned into moves inside the policy: it acts on the figure's env as it is
        return load_dqn(learned.team[i], config, **(learned.team_search or {})), config
    if name == "drl_ec3":
        return load_ddpg(learned.drl_ec3[i], config), ec3_config(config, learned.drl_ec3[i])
    from uav_torchrl.baselines import make_baseline

    env = UAVNavigationEnv(config, num_envs=1, seed=rep["eval_seeds"][0])
    return make_baseline(name, env, **dict(options or {})), config

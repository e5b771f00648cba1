"""Figure recipes' configs: ``resolve`` (quick=true), ``replicates``, env overrides, the shared preamble ``setup``."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from uav_torchrl.cli import checked_env_config, fail, integer, run_or_exit
from uav_torchrl.envs import UAVEnvConfig
from uav_torchrl.training.hydra_configs import register_configs

register_configs()  # _env_fields_unset: the figure recipes' env node (env.<field>=... without +)

CONFIGS = str(Path(__file__).resolve().parents[2] / "configs")
ZONE_UNIT = "zone widths"


def command_line_overrides() -> list[str]:
    """The Hydra overrides of this run's command line ([] outside a Hydra app)."""
    from hydra.core.hydra_config import HydraConfig

    return list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []


def resolve(cfg: DictConfig, overrides: Sequence[str] | None = None, log=print) -> DictConfig:
    """The recipe config, with ``quick_profile`` merged over it when ``quick=true``.

    ``overrides``: the command line's Hydra overrides (default: this Hydra run's). A value given
    there wins over the quick profile; a profile list named ``overrides`` (training overrides)
    goes before the command line's list. What quick=true changed is printed in one line.
    Also sets ``torch.set_num_threads(num_threads)``, drops the unset (null) env fields and reads one
    name given for a list (``policies=lloyd``) as a list of one.
    """
    overrides = command_line_overrides() if overrides is None else list(overrides)
    given = {o.lstrip("~+").split("=", 1)[0] for o in overrides}
    cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    cfg.env = {k: v for k, v in (cfg.get("env") or {}).items() if v is not None}
    for key in ("policies", "compare", "learned"):  # policies=lloyd is the one method lloyd, not its letters
        if isinstance(cfg.get(key), str):
            cfg[key] = [cfg[key]]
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
    integer("num_threads", cfg.get("num_threads", 1), 1)
    torch.set_num_threads(int(cfg.get("num_threads", 1)))
    check_inputs(cfg)
    return cfg


LEARNED_METHODS = ("dqn", "navigator", "team", "drl_ec3")


def check_inputs(cfg: DictConfig) -> None:
    """A one-line ValueError naming the key and the value, before any training: seeds, the env
    fields (and their floor-plan file), the methods named in ``policies`` / ``compare`` / ``learned``
    and every checkpoint path given."""
    from uav_torchrl.baselines import BASELINES

    integer("seeds", cfg.seeds, 1)
    checked_env_config(cfg.get("env"))
    allowed = sorted(set(BASELINES) | set(LEARNED_METHODS))
    for key in ("policies", "compare"):
        for name in cfg.get(key) or []:
            if name not in allowed:
                fail(key, list(cfg[key]), f"unknown policy {name!r}; allowed: {allowed}")
    if set(cfg.get("learned") or []) - {"dqn", "navigator", "team"}:
        fail("learned", list(cfg.learned), "must name some of dqn, navigator and team")
    given = cfg.get("checkpoints")
    if given is not None and not isinstance(given, DictConfig):
        fail("checkpoints", given, "must be a mapping {method: PATH or [PATH, ...]}, e.g. 'checkpoints={team: PATH}'")
    for key, paths in _leaves(OmegaConf.to_container(given) if isinstance(given, DictConfig) else {}).items():
        for path in [paths] if isinstance(paths, str) else paths or []:
            if not os.path.exists(path):
                fail(f"checkpoints.{key}", path, "no such checkpoint")
            check_kind(key, path)


KIND_KEYS = {"team": "team", "drl_ec3": "drl_ec3"}
"""The checkpoints.<key> that hold a team navigator or DRL-EC3; every other key (dqn, navigator, a
learning rate, a loss/observation) holds a Q-network (evaluation.checkpoint_kind "dqn")."""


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


def check_kind(key: str, path: str) -> None:
    """A one-line ValueError when the checkpoint given as ``checkpoints.<key>`` (a run's checkpoint.pt
    stands for the policy it selected) holds another kind of policy than the key names."""
    from uav_torchrl.evaluation import checkpoint_kind
    from uav_torchrl.training import load_checkpoint

    try:
        kind = checkpoint_kind(load_checkpoint(selected_policy(path)))
    except ValueError as exc:
        fail(f"checkpoints.{key}", path, str(exc))
    expected = KIND_KEYS.get(key, "dqn")
    if kind != expected:
        words = {"team": "a team navigator", "dqn": "a DQN (Q-network)", "drl_ec3": "a DRL-EC3 (DDPG)"}
        right = next((k for k, v in KIND_KEYS.items() if v == kind), "dqn (or navigator)")
        fail(f"checkpoints.{key}", path, f"{words[kind]} checkpoint: give it as checkpoints.{right}")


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
        from uav_torchrl.checkpoint import load_checkpoint

        return UAVEnvConfig(**load_checkpoint(checkpoint)["env_config"])
    env = cfg.get("env") or {}
    return UAVEnvConfig.paper(**(OmegaConf.to_container(env, resolve=True) if OmegaConf.is_config(env) else dict(env)))


def _leaves(tree: Any, prefix: str = "") -> dict[str, Any]:
    """{"a.b.c": value} for every leaf of a nested mapping (an empty mapping has none); used by
    ``resolve`` (the quick profile) and ``cached_run`` (config comparison)."""
    if isinstance(tree, Mapping):
        out: dict[str, Any] = {}
        for k, v in tree.items():
            out.update(_leaves(v, f"{prefix}{k}."))
        return out
    return {prefix[:-1]: tree}


def run_dir_of_hydra() -> str:
    from hydra.core.hydra_config import HydraConfig

    return HydraConfig.get().runtime.output_dir


def figure_main(name: str, figure: Callable[[DictConfig], Any]) -> Callable[[], Any]:
    """A figure recipe's entry point: ``@hydra.main`` over configs/recipe/<name>.yaml running
    ``figure(cfg)`` under run_or_exit (a bad input: one line, exit code 2)."""
    import hydra

    @hydra.main(config_path=os.path.join(CONFIGS, "recipe"), config_name=name, version_base="1.3")
    def main(cfg: DictConfig) -> None:
        run_or_exit(figure, cfg)

    return main


def setup(cfg: DictConfig) -> tuple[float, str, DictConfig, list[dict], dict[str, Any]]:
    """(start time, Hydra run folder, resolved config, replicates, env overrides) of a figure recipe."""
    start = time.perf_counter()
    run_dir = run_dir_of_hydra()
    cfg = resolve(cfg)
    return start, run_dir, cfg, replicates(cfg), OmegaConf.to_container(cfg.env, resolve=True)

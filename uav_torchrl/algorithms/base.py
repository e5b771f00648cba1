"""What the one training loop (training/runner.py) needs of a learner: the ``Learner`` interface.

A learner builds its TorchRL parts from the run config in ``__init__(cfg, run_dir)`` and offers:

    env_config, eval_config     the UAVEnvConfig of training and of the evaluation env
    policy                      the greedy move policy on the plain env (validation, final evaluation)
    weights                     the module whose state_dict is the checkpoint's ``weights_key`` entry
                                (keep-best keeps it, best_policy.pt holds it)
    model_record                the checkpoint's "model_cfg" (what ``policies.load_policy`` rebuilds)
    total_frames                the frames the run reaches (frames = scenario-slots)
    collect() -> (data, frames) one batch of experience and the frames it holds
    learn(data, counters)       the batch's updates (counters.updates advanced); "train/..." metrics
    state() / restore(ckpt)     everything beyond the counters that exact resume needs
    begin(progress) -> dict     once, in a fresh run before the first validation (e.g. a warm start);
                                what it returns goes to metrics.json
    close()                     shut collectors down

``validate(cfg)`` (a static method) raises one-line ValueErrors; ``config_keys`` lists the config
sections and keys the learner reads (training/config_keys.py refuses any other).
"""

from __future__ import annotations

import dataclasses
import functools
import os
import re
from pathlib import Path
from typing import Any, ClassVar

import torch
import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException


class Learner:
    """Defaults of the optional parts of the interface (see the module docstring)."""

    # config keys read (dotted prefixes) beyond the runner's own (training/config_keys.py COMMON_KEYS)
    config_keys: ClassVar[tuple[str, ...]] = ()
    weights_key: ClassVar[str] = "model"
    logged: ClassVar[tuple[str, ...]] = ("coverage_score", "fairness", "mean_sinr_db", "episode_reward", "crash_rate")
    record_extra: dict[str, Any] = {}
    title: str = ""

    env_config: Any
    eval_config: Any
    policy: Any
    weights: torch.nn.Module
    model_record: dict
    total_frames: int

    @staticmethod
    def validate(cfg: DictConfig) -> None:
        """The learner's own config checks (one-line ValueErrors naming the key)."""

    def collect(self) -> tuple[Any, int]:
        raise NotImplementedError

    def learn(self, data, counters) -> dict[str, float]:
        raise NotImplementedError

    def state(self) -> dict[str, Any]:
        raise NotImplementedError

    def restore(self, ckpt: dict[str, Any]) -> None:
        raise NotImplementedError

    def begin(self, progress: bool) -> dict[str, Any]:
        return {}

    def run_info(self) -> dict[str, Any]:
        """metrics.json entries of the finished run beyond the runner's own."""
        return {}

    def close(self) -> None:
        collector = getattr(self, "collector", None)
        if collector is not None:
            collector.shutdown()


def positive_int(name: str, value: Any) -> int:
    """``value`` if it is an int > 0, else a one-line ValueError naming ``name``."""
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise ValueError(f"{name}={value!r}: must be a positive integer")
    return value


def positive_number(name: str, value: Any) -> float:
    """``value`` if it is a number > 0, else a one-line ValueError naming ``name``."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not value > 0:
        raise ValueError(f"{name}={value!r}: must be a number > 0")
    return float(value)


def non_negative(name: str, value: Any) -> float:
    """``value`` if it is a number >= 0, else a one-line ValueError naming ``name``."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0:
        raise ValueError(f"{name}={value!r}: must be a number >= 0")
    return float(value)


def checkpoint_dir(path: str) -> str:
    """The run folder of a ``resume=`` path (a run folder or a checkpoint.pt in it)."""
    return path if os.path.isdir(path) else os.path.dirname(os.path.abspath(path))


CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@functools.lru_cache(maxsize=None)
def config_schema(file: str, section: str | None = None) -> type:
    """A dataclass of the shipped config file ``configs/<file>`` (its ``section``): one field per key,
    typed and defaulted by the shipped value, so the code's defaults are the shipped config's."""
    tree = yaml.safe_load((CONFIGS / file).read_text())
    values = tree[section] if section else tree
    name = "".join(p.title() for p in re.split(r"[^A-Za-z0-9]+", f"{file.rsplit('.', 1)[0]} {section or ''}") if p)
    fields = [(k, type(v) if v is not None else Any, dataclasses.field(default=v)) for k, v in values.items()]
    return dataclasses.make_dataclass(name, fields)


def check_section(cfg: DictConfig, key: str, schema: type) -> None:
    """cfg's section ``key`` against the dataclass ``schema`` (its fields and their types): an unknown
    key or a value of the wrong type is a one-line ValueError naming it."""
    try:
        OmegaConf.merge(OmegaConf.structured(schema), OmegaConf.select(cfg, key))
    except OmegaConfBaseException as exc:
        detail = str(exc).splitlines()[0].replace(f"'{schema.__name__}'", key)
        raise ValueError(f"{key}: {detail}") from None

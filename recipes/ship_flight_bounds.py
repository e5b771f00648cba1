"""Solve the flight-aware bound of every built-in env preset and ship it in the package.

    python recipes/ship_flight_bounds.py                 # configs/env/*.yaml, as evaluate.py composes them
    python recipes/ship_flight_bounds.py presets=[small]  # only these (the others already shipped are kept)

Writes uav_torchrl/baselines/flight_bounds.json ({cache key: result}); solve_flight_bound reads it
first, so the default evaluation of a preset never solves its bound again. Rerun it when the LP
(BOUND_VERSION) or a preset changes. The paper preset takes minutes of one CPU core, small (masses on
2 x 2 zone squares, default_block) about 80 s, ec3 a second.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from uav_torchrl.baselines.flight_bound import SHIPPED_PATH, bound_cache_key, solve_flight_bound
from uav_torchrl.cli import run_or_exit
from uav_torchrl.envs import UAVEnvConfig
from uav_torchrl.jsonio import dump_json
from uav_torchrl.training.hydra_configs import register_configs

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def preset_config(name: str) -> UAVEnvConfig:
    """The env config evaluate.py builds for ``env=name`` with no other override."""
    register_configs()
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        cfg = compose("evaluate", overrides=[f"env={name}"])
    return UAVEnvConfig.paper(**OmegaConf.to_container(cfg.env, resolve=True))


def main(argv: list[str]) -> None:
    presets = sorted(p.stem for p in (CONFIGS / "env").glob("*.yaml"))
    for token in argv:
        key, _, value = token.partition("=")
        if key != "presets":
            raise ValueError(f"{token}: unknown argument; allowed: presets=[{','.join(presets)}]")
        chosen = [v.strip() for v in value.strip("[]").split(",") if v.strip()]
        unknown = sorted(set(chosen) - set(presets))
        if unknown:
            raise ValueError(f"presets={value}: unknown preset {unknown[0]!r}; allowed: {presets}")
        presets = chosen
    torch.set_num_threads(1)
    for name in presets:
        config = preset_config(name)
        key = bound_cache_key(config, 5)
        result = solve_flight_bound(config, coarse_slots=5, time_limit_s=6 * 3600.0)  # also cached in outputs/cache/flight_bound
        shipped = json.loads(SHIPPED_PATH.read_text()) if SHIPPED_PATH.is_file() else {}
        shipped = {k: v for k, v in shipped.items() if v["preset"] != name}  # one entry per preset
        shipped[key] = {**{k: v for k, v in result.items() if k != "cached"}, "preset": name}
        dump_json(dict(sorted(shipped.items(), key=lambda kv: kv[1]["preset"])), SHIPPED_PATH)
        print(f"{name}: bound {result['bound']:.4f} ({result['cpu_time_s']:.0f} s CPU) -> {SHIPPED_PATH} [{key}]")


if __name__ == "__main__":
    run_or_exit(main, sys.argv[1:])

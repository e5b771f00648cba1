"""Solve the flight-aware bound of every built-in env preset and ship it in the package.

    python recipes/ship_flight_bounds.py                 # configs/env/*.yaml, as evaluate.py composes them,
                                                         # and the paper preset at fig2a's ranges
    python recipes/ship_flight_bounds.py presets=[small]  # only these (the others already shipped are kept)
    python recipes/ship_flight_bounds.py presets=[] ranges=[1.0,1.5]   # only these ranges of the paper preset

Writes uav_torchrl/baselines/flight_bounds.json ({cache key: result}); solve_flight_bound reads it
first, so the default evaluation of a preset and fig2a's default ranges never solve a bound again.
Rerun it when the LP (BOUND_VERSION) or a preset changes. Each bound takes one to two minutes of one
CPU core (the Lagrangian solve, time_limit_s=600 at most), ec3 a second.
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


FIG2A_RANGES = [1.0, 1.5, 2.0, 2.5, 3.5, 4.0]
"""fig2a's coverage ranges (zone widths) besides the paper preset's own 3 (configs/recipe/fig2a_coverage_vs_range.yaml)."""


def _listed(token: str, value: str) -> list[str]:
    return [v.strip() for v in value.strip("[]").split(",") if v.strip()]


def main(argv: list[str]) -> None:
    presets = sorted(p.stem for p in (CONFIGS / "env").glob("*.yaml"))
    ranges = list(FIG2A_RANGES)
    for token in argv:
        key, _, value = token.partition("=")
        if key == "presets":
            chosen = _listed(token, value)
            unknown = sorted(set(chosen) - set(presets))
            if unknown:
                raise ValueError(f"presets={value}: unknown preset {unknown[0]!r}; allowed: {presets}")
            presets = chosen
        elif key == "ranges":
            try:
                ranges = [float(v) for v in _listed(token, value)]
            except ValueError:
                raise ValueError(f"ranges={value}: must be a list of numbers (zone widths)") from None
            if any(r <= 0 for r in ranges):
                raise ValueError(f"ranges={value}: every range must be > 0 zone widths")
        else:
            raise ValueError(f"{token}: unknown argument; allowed: presets=[{','.join(presets)}], ranges=[...]")
    torch.set_num_threads(1)
    jobs = [(name, preset_config(name), None) for name in presets]
    paper = preset_config("paper")
    jobs += [("paper", paper.replace(coverage_range_m=r * paper.zone_m), r) for r in ranges]
    for name, config, range_zones in jobs:
        key = bound_cache_key(config, 5)
        result = solve_flight_bound(config, coarse_slots=5, time_limit_s=600.0)  # also cached in outputs/cache/flight_bound
        shipped = json.loads(SHIPPED_PATH.read_text()) if SHIPPED_PATH.is_file() else {}
        # one entry per preset and range
        shipped = {k: v for k, v in shipped.items() if (v["preset"], v.get("range_zones")) != (name, range_zones)}
        shipped[key] = {**{k: v for k, v in result.items() if k != "cached"}, "preset": name,
                        **({"range_zones": range_zones} if range_zones is not None else {})}
        order = sorted(shipped.items(), key=lambda kv: (kv[1]["preset"], kv[1].get("range_zones") or 0.0))
        dump_json(dict(order), SHIPPED_PATH)
        at = f" at R_c = {range_zones:g} zone widths" if range_zones is not None else ""
        print(f"{name}{at}: bound {result['bound']:.4f} ({result['solve_time_s']:.0f} s solve, "
              f"{result['cpu_time_s']:.0f} s CPU) -> {SHIPPED_PATH} [{key}]", flush=True)


if __name__ == "__main__":
    run_or_exit(main, sys.argv[1:])

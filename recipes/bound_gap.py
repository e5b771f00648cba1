"""Where the flight-aware bound's looseness comes from (docs/evaluation.md, "What keeps it loose").

    python recipes/bound_gap.py                         # paper preset, R_c = 3 zone widths
    python recipes/bound_gap.py range_zones=2 seeds=1 cells=2 time_limit_s=120

Prints, per coarse time, the LP's covered fraction (the soft maximiser of its smoothed Lagrangian)
beside the shipped team navigator's instantaneous covered fraction (mean over the test seeds
100000...), and the static cover bound (``static_cover_bound``: at most this fraction of the zones
is covered in any slot), and writes them to outputs/bound_gap/bound_gap_<range>.json.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from uav_torchrl.cli import run_or_exit
from uav_torchrl.jsonio import dump_json

CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "team_navigator_paper_hall.pt"


def main(argv: list[str]) -> None:
    opts = {"range_zones": 3.0, "seeds": 3, "cells": 4, "time_limit_s": 300.0}
    for token in argv:
        key, _, value = token.partition("=")
        if key not in opts:
            raise ValueError(f"{token}: unknown argument; allowed: {', '.join(f'{k}=' for k in opts)}")
        try:
            opts[key] = type(opts[key])(value)
        except ValueError:
            raise ValueError(f"{key}={value}: must be a number") from None
        if opts[key] <= 0:
            raise ValueError(f"{key}={value}: must be > 0")
    torch.set_num_threads(1)
    from uav_torchrl.baselines.flight_bound import (build_flight_lp, lagrangian_solve, lp_coverage_profile,
                                                    static_cover_bound)
    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.evaluation import run_episode
    from uav_torchrl.training.checkpoint import load_policy

    config = UAVEnvConfig.paper()
    config = config.replace(coverage_range_m=opts["range_zones"] * config.zone_m)
    lp = build_flight_lp(config, 5, 1)
    bound, v = lagrangian_solve(lp, time_limit_s=600.0, verbose=True)
    profile, soft = lp_coverage_profile(lp, v, config.num_zones)
    curves = []
    for seed in range(100000, 100000 + int(opts["seeds"])):
        env = UAVNavigationEnv(config, num_envs=1, seed=seed)
        out = run_episode(load_policy(str(CHECKPOINT), env), env)
        curves.append(out["coverage_curve"][0].numpy())
        print(f"team navigator, seed {seed}: coverage score {float(out['coverage_score'][0]):.4f}", flush=True)
    team = np.mean(curves, 0)
    static = static_cover_bound(config, int(opts["cells"]), opts["time_limit_s"])
    print(f"bound {bound:.4f} (soft LP point {soft:.4f}); static cover bound {static['bound']:.4f} "
          f"(best placement found {static['best']:.4f}, {static['time_s']:.0f} s)")
    print("| slots | LP covered fraction | team navigator |\n|---|---|---|")
    for lo in range(0, config.episode_steps, 20):
        sel = [j for j, t in enumerate(lp.times) if lo < t <= lo + 20]
        print(f"| {lo + 1}-{lo + 20} | {np.mean(profile[sel]):.3f} | {np.mean(team[lo + 1:lo + 21]):.3f} |")
    out = Path("outputs/bound_gap") / f"bound_gap_{opts['range_zones']:g}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    dump_json({"options": opts, "bound": bound, "soft_lp_score": soft, "times": lp.times, "lp_profile": profile.tolist(),
               "team_curve": team.tolist(), "static_cover": static}, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    run_or_exit(main, sys.argv[1:])

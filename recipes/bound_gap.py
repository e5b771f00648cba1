"""Where the flight-aware bound's looseness comes from (docs/evaluation.md, "What keeps it loose").

    python recipes/bound_gap.py                         # paper preset, R_c = 3 zone widths
    python recipes/bound_gap.py range_zones=2 seeds=1 cells=2 time_limit_s=120
    python recipes/bound_gap.py slice_cuts=1 cells=2   # also the bound with per-coarse-time cover cuts

Prints, per coarse time, the LP's covered fraction (the soft maximiser of its smoothed Lagrangian)
beside the shipped team navigator's instantaneous covered fraction (mean over the test seeds
100000...), and the static cover bound (``static_cover_bound``: at most this fraction of the zones
is covered in any slot), and writes them to outputs/bound_gap/bound_gap_<range>.json. With
slice_cuts=1 it also adds to the LP, for every coarse time tau_j, the row sum_m Y[j, m] <= n_j U_j,
U_j the certified optimum of the cover LP on cells (``slice_cover_lp``) with each take-off group's
UAVs in the cells their flight can reach by the last slot tau_j stands for, and bounds it again.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from uav_torchrl.cli import run_or_exit
from uav_torchrl.jsonio import dump_json

CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "team_navigator_paper_hall.pt"


def slice_cover_lp(config, cells: int, limit_m: float) -> float:
    """Zones (not a fraction) that K UAVs can cover at most in one slot when group g's UAVs are in
    cells whose zone lies within limit_m of flight (the distance lower bound) from its start zones:
    the LP relaxation of static_cover_bound's programme, per group, certified from its duals."""
    import scipy.sparse as sp
    from scipy.optimize import linprog

    from uav_torchrl.baselines import flight_bound as fb
    from uav_torchrl.world import zone_centres_m

    c, g, m, sub = config, config.grid_size, config.num_zones, cells
    lb = fb.zone_distance_lower_bound_m(c).numpy()
    centres = zone_centres_m(c.area_m, g).double().numpy()
    row, col = np.meshgrid(np.arange(g * sub), np.arange(g * sub), indexing="ij")
    lo = np.stack([col.ravel(), row.ravel()], -1) * (c.zone_m / sub)
    gap = np.maximum(0.0, np.maximum(lo[:, None, :] - centres[None], centres[None] - lo[:, None, :] - c.zone_m / sub))
    zone = (row.ravel() // sub) * g + col.ravel() // sub
    cover = ((gap * gap).sum(-1) <= c.coverage_range_m ** 2 * (1 + 1e-9)) & fb.generous_cover(c, 0.0).numpy()[zone]
    cap = np.minimum(cover.sum(1), fb.max_zones_in_disk(c.coverage_range_m / c.zone_m)).astype(float)
    groups = fb.start_groups(c)
    alive = [np.nonzero(lb[start].min(0)[zone] <= limit_m + 1e-9)[0] for start, _ in groups]
    nx = sum(len(a) for a in alive)
    r, k, v, er, ec, off = [], [], [], [], [], 0
    for gi, a in enumerate(alive):
        ci, mi = np.nonzero(cover[a])
        r += [mi, np.full(len(a), m)]
        k += [off + ci, off + np.arange(len(a))]
        v += [-np.ones(len(ci)), -cap[a]]
        er.append(np.full(len(a), gi))
        ec.append(off + np.arange(len(a)))
        off += len(a)
    r += [np.arange(m), np.full(m, m)]
    k += [nx + np.arange(m)] * 2
    v += [np.ones(m)] * 2
    a_ub = sp.csr_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(k))), shape=(m + 1, nx + m))
    a_eq = sp.csr_matrix((np.ones(nx), (np.concatenate(er), np.concatenate(ec))), shape=(len(groups), nx + m))
    b_eq = np.array([float(n) for _, n in groups])
    cost = np.r_[np.zeros(nx), -np.ones(m)]
    bounds = np.zeros((nx + m, 2))
    bounds[:nx, 1], bounds[nx:, 1] = c.num_uavs, 1.0
    res = linprog(cost, A_ub=a_ub, b_ub=np.zeros(m + 1), A_eq=a_eq, b_eq=b_eq, bounds=bounds, method="highs")
    duals = np.r_[res.ineqlin.marginals, res.eqlin.marginals]
    return -fb.certified_lower_bound(cost, sp.vstack([a_ub, a_eq]).tocsr(), np.r_[np.full(m + 1, -np.inf), b_eq],
                                     np.r_[np.zeros(m + 1), b_eq], bounds[:, 0], bounds[:, 1], duals)


def greedy_link_free(config) -> float:
    """The covered fraction of a real placement of K UAVs, links dropped: greedy maximum coverage over
    the half-zone points (zone centres, corners, edge midpoints; the env's own coverage rule)."""
    from uav_torchrl.baselines import zone_graph
    from uav_torchrl.baselines.milp import candidate_points

    _, cover, _ = candidate_points(zone_graph(config), config, "half", 1)
    covered = torch.zeros(config.num_zones, dtype=torch.bool)
    for _ in range(config.num_uavs):
        covered |= cover[int((cover & ~covered).sum(1).argmax())]
    return float(covered.float().mean())


def with_slice_cuts(lp, config, cells: int):
    """The FlightLP with one row per coarse time j: sum_m Y[j, m] <= n_j U_j (slice_cover_lp at the
    flight of tau_j plus the slots it stands for), and the caps U_j / M [times]."""
    from dataclasses import replace

    import scipy.sparse as sp

    from uav_torchrl.baselines.flight_bound import _slot_assignment

    times, count, reach = _slot_assignment(config.episode_steps, 5)
    seen: dict[float, float] = {}
    caps = []
    for j, tau in enumerate(times):
        limit = (tau + reach[j]) * config.step_length_m
        caps.append(seen.setdefault(limit, slice_cover_lp(config, cells, limit)) if count[j] else 0.0)
    y0 = len(lp.c) - len(lp.y_time)
    rows = [j for j in range(len(times)) if count[j]]
    cols = [y0 + np.nonzero(lp.y_time == j)[0] for j in rows]
    extra = sp.csr_matrix((np.ones(sum(len(x) for x in cols)),
                           (np.concatenate([np.full(len(x), i) for i, x in enumerate(cols)]), np.concatenate(cols))),
                          shape=(len(rows), len(lp.c)))
    cut = replace(lp, a_ub=sp.vstack([lp.a_ub, extra]).tocsr(), b_ub=np.r_[lp.b_ub, [count[j] * caps[j] for j in rows]])
    return cut, np.array(caps) / config.num_zones


def main(argv: list[str]) -> None:
    opts = {"range_zones": 3.0, "seeds": 3, "cells": 4, "time_limit_s": 300.0, "slice_cuts": 0}
    for token in argv:
        key, _, value = token.partition("=")
        if key not in opts:
            raise ValueError(f"{token}: unknown argument; allowed: {', '.join(f'{k}=' for k in opts)}")
        try:
            opts[key] = type(opts[key])(value)
        except ValueError:
            raise ValueError(f"{key}={value}: must be a number") from None
        if opts[key] <= 0 and key != "slice_cuts":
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
    static["greedy_link_free"] = greedy_link_free(config)  # a placement that reaches this exists
    print(f"bound {bound:.4f} (soft LP point {soft:.4f}); static cover bound {static['bound']:.4f} "
          f"(best placement found {static['best']:.4f}, {static['time_s']:.0f} s); a real placement, links "
          f"dropped, covers {static['greedy_link_free']:.4f} (greedy over half-zone points)")
    print("| slots | LP covered fraction | team navigator |\n|---|---|---|")
    for lo in range(0, config.episode_steps, 20):
        sel = [j for j, t in enumerate(lp.times) if lo < t <= lo + 20]
        print(f"| {lo + 1}-{lo + 20} | {np.mean(profile[sel]):.3f} | {np.mean(team[lo + 1:lo + 21]):.3f} |")
    extra = {}
    if opts["slice_cuts"]:
        cut, caps = with_slice_cuts(lp, config, int(opts["cells"]))
        start = np.zeros(cut.a_ub.shape[0])
        start[lp.flow["disk_rows"]] = 1.0
        tighter, _ = lagrangian_solve(cut, start, time_limit_s=900.0, verbose=True)
        print(f"with the slice cuts: bound {tighter:.4f} (without {bound:.4f}); caps every 20 slots: "
              + ", ".join(f"{u:.3f}" for u in caps[::4]))
        extra = {"slice_cut_bound": tighter, "slice_caps": caps.tolist()}
    out = Path("outputs/bound_gap") / f"bound_gap_{opts['range_zones']:g}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    dump_json({"options": opts, "bound": bound, "soft_lp_score": soft, "times": lp.times, "lp_profile": profile.tolist(),
               "team_curve": team.tolist(), "static_cover": static, **extra}, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    run_or_exit(main, sys.argv[1:])

"""Paper Fig. 2(a): coverage score vs coverage range, every method, with the flight-aware upper bound
(the LP of baselines/flight_bound.py, cached per config) and the static greedy placement (which ignores
the flight from the take-off corners, so it is no bound).

    python recipes/fig2a_coverage_vs_range.py                         # full fidelity (trains the DQN, navigator, DRL-EC3)
    python recipes/fig2a_coverage_vs_range.py seeds=3 quick=true hydra.run.dir=/tmp/fig2a
    python recipes/fig2a_coverage_vs_range.py "checkpoints={dqn: [a.pt, b.pt, c.pt], navigator: nav.pt, drl_ec3: ec3.pt}"

Writes fig2a_coverage_vs_range.{png,csv,json} into the run folder. CSV: one row per method and
range: method, range_zones, range_m, coverage_mean, coverage_ci_low, coverage_ci_high, n,
fairness_mean, per-seed values.
"""

from __future__ import annotations

import time

import hydra
from omegaconf import DictConfig, OmegaConf

from uav_torchrl import figures as F
from uav_torchrl.cli import run_or_exit

NAME = "fig2a_coverage_vs_range"


def figure(cfg: DictConfig) -> None:
    start, run_dir, cfg, reps, env_cfg = F.setup(cfg)
    learned = F.learned_policies(cfg, env_cfg, reps)
    policies, base = learned.policies, learned.base

    from uav_torchrl.baselines import coverage_upper_bound, solve_flight_bound

    zone = base.zone_m
    options = OmegaConf.to_container(cfg.baseline_options, resolve=True)
    per_point: dict[str, list[list[dict]]] = {p: [] for p in policies}
    bound: list[list[float]] = []
    flight: list[list[float]] = []
    configs = [base.replace(coverage_range_m=float(r) * zone) for r in cfg.ranges_zones]
    for r, config in zip(cfg.ranges_zones, configs):
        for name in policies:
            values = []
            for rep in reps:
                policy, econf = F.policy_for(name, config, rep, learned, options.get(name))
                values.append(F.evaluate(policy, econf, rep["eval_seeds"]))
            per_point[name].append(values)
            print(f"R_c={r:.2f} zones {name:13s} coverage={F.band(v['coverage_score'] for v in values)['mean']:.3f}")
        if cfg.upper_bound:
            opts = OmegaConf.to_container(cfg.upper_bound_options, resolve=True)
            bound.append([coverage_upper_bound(config, seed=rep["eval_seeds"][0], **opts)["coverage_score"] for rep in reps])
    # the flight-aware bounds last (LPs of minutes each unless shipped or cached): every policy's
    # numbers are in before the longest part starts
    opts = {"cache_dir": f"{cfg.cache_dir}/flight_bound", **OmegaConf.to_container(cfg.flight_bound_options, resolve=True)}
    for r, config in zip(cfg.ranges_zones, configs):
        if cfg.flight_bound:  # one value per config (it holds for every seed), cached under cache_dir
            try:  # the Lagrangian bound is certified at any time limit; only method=highs can stop short
                value = solve_flight_bound(config, **opts)["bound"]
                print(f"R_c={r:.2f} zones flight-aware upper bound={value:.3f}")
            except RuntimeError as exc:
                value = None
                print(f"R_c={r:.2f} zones flight-aware upper bound: left out, {exc}")
            flight.append([value] * len(reps))

    # ---- CSV rows and plot
    rows, summary = [], {}
    plt = F.apply_style()
    fig, ax = plt.subplots(figsize=(8.4, 4.2))
    x = [float(r) for r in cfg.ranges_zones]
    series = [(p, [[v["coverage_score"] for v in vals] for vals in per_point[p]],
               [[v["fairness"] for v in vals] for vals in per_point[p]]) for p in policies]
    if bound:
        series.append(("upper_bound", bound, [[None] * len(b) for b in bound]))
    if flight:
        series.append(("flight_bound", flight, [[None] * len(b) for b in flight]))
    for name, cov, fair in series:
        stats = [F.band(c) for c in cov]
        style = F.series_style(name)
        if name == "upper_bound":
            style.update(linestyle=":", marker=None)
        if name == "flight_bound":
            style.update(linestyle="--", marker=None)
        F.plot_band(ax, x, stats, style)
        summary[name] = {"coverage_mean": [s["mean"] for s in stats],
                         "monotone_violations": F.monotone_violations([s["mean"] for s in stats], True, 0.005),
                         "roughness": F.roughness([s["mean"] for s in stats])}
        for xi, s, c, f in zip(x, stats, cov, fair):
            rows.append({"method": name, "range_zones": xi, "range_m": xi * zone, "coverage_mean": s["mean"],
                         "coverage_ci_low": s["ci_low"], "coverage_ci_high": s["ci_high"], "n": s["n"],
                         "fairness_mean": F.band(f)["mean"] if f and f[0] is not None else None,
                         "per_seed": ";".join("" if v is None else f"{v:.5f}" for v in c)})
    ax.axvspan(2.4, 3.1, color="0.85", alpha=0.5, lw=0, label="paper: DRL-JSAC best (2.4-3.1)")
    ax.set_xlabel(f"coverage range $R_c$ ({F.ZONE_UNIT}; 1 = {zone:.3f} m)")
    ax.set_ylabel("coverage score (mean over zones of $F_m/T$)")
    ax.set_ylim(bottom=0)
    ax.set_title(f"Fig. 2(a): coverage vs range, K={base.num_uavs}, {F.band_note(len(reps))}")
    # the legend (and any note) beside the axes, so that it covers no data
    legend = ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), ncol=1, framealpha=0.9, borderaxespad=0.0)
    if not learned.drl_ec3:
        ax.annotate(f"DRL-EC3 {learned.drl_ec3_status}", xy=(1.02, 0.0), xycoords="axes fraction", ha="left",
                    va="bottom", fontsize=7, wrap=True, annotation_clip=False)
    legend.set_in_layout(True)
    paths = F.write_outputs(run_dir, NAME, fig, rows, cfg, reps, start,
                            columns=["method", "range_zones", "range_m", "coverage_mean", "coverage_ci_low",
                                     "coverage_ci_high", "n", "fairness_mean", "per_seed"],
                            env_config=base.to_dict(), **learned.record(), summary=summary)
    print(f"wrote {paths['png']} (+ .csv, .json) in {time.perf_counter() - start:.0f} s")


@hydra.main(config_path="../configs/recipe", config_name=NAME, version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_or_exit(figure, cfg)


if __name__ == "__main__":
    run_or_exit(main)

"""Paper Fig. 2(a): coverage score vs coverage range, every method, with the flight-aware upper bound
(the certified Lagrangian value of the LP of baselines/flight_bound.py: shipped for the paper preset's
7 ranges, else solved and cached per config) and the static greedy placement (which ignores the
flight from the take-off corners, so it is no bound).

    python recipes/fig2a_coverage_vs_range.py                         # full fidelity (trains the DQN, navigator, DRL-EC3)
    python recipes/fig2a_coverage_vs_range.py seeds=3 quick=true hydra.run.dir=/tmp/fig2a
    python recipes/fig2a_coverage_vs_range.py "checkpoints={dqn: [a.pt, b.pt, c.pt], navigator: nav.pt, drl_ec3: ec3.pt}"
    python recipes/fig2a_coverage_vs_range.py replot=docs/figures/fig2a_coverage_vs_range.csv   # redraw a run's CSV, today's bounds

Writes fig2a_coverage_vs_range.{png,csv,json} into the run folder. CSV: one row per method and
range: method, range_zones, range_m, coverage_mean, coverage_ci_low, coverage_ci_high, n,
fairness_mean, per-seed values.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from uav_torchrl import figures as F
from uav_torchrl.cli import run_or_exit
from uav_torchrl.evaluation import solver_log

NAME = "fig2a_coverage_vs_range"


def csv_series(path: str, ranges: list[float]) -> tuple[list[tuple[str, list, list]], int]:
    """The methods of a fig2a CSV (the flight-aware bound left out: it is recomputed), as plotted
    series [(method, per range the per-seed coverage, per range [fairness_mean])], and the replicates."""
    import csv

    if not Path(path).is_file():
        raise ValueError(f"replot={path}: no such CSV file")
    series: dict[str, tuple[list, list]] = {}
    reps = 1
    for row in csv.DictReader(Path(path).open()):
        if row["method"] == "flight_bound" or float(row["range_zones"]) not in ranges:
            continue
        cov, fair = series.setdefault(row["method"], ([], []))
        values = [float(v) for v in row["per_seed"].split(";") if v]
        reps = max(reps, len(values))
        cov.append(values)
        fair.append([float(row["fairness_mean"])] if row["fairness_mean"] else [None])
    for name, (cov, _) in series.items():
        if len(cov) != len(ranges):
            raise ValueError(f"replot={path}: {name} has {len(cov)} of the {len(ranges)} ranges_zones")
    return [(name, cov, fair) for name, (cov, fair) in series.items()], reps


def figure(cfg: DictConfig) -> None:
    start, run_dir, cfg, reps, env_cfg = F.setup(cfg)
    from uav_torchrl.baselines import coverage_upper_bound

    if cfg.get("replot"):  # the methods from a CSV, the bounds of today's code (shipped: instant)
        from uav_torchrl.envs import UAVEnvConfig

        base = UAVEnvConfig.paper(**{k: v for k, v in env_cfg.items() if v is not None})
        series, n_reps = csv_series(str(cfg.replot), [float(r) for r in cfg.ranges_zones])
        flight = bounds_series(cfg, [base.replace(coverage_range_m=float(r) * base.zone_m) for r in cfg.ranges_zones],
                               n_reps)
        fewer = [f"{name}: {len(cov[0])} seed{'s' if len(cov[0]) > 1 else ''}" for name, cov, _ in series
                 if len(cov[0]) < n_reps]  # e.g. a method added to the CSV from a run of its own
        note = "; ".join([f"methods from {cfg.replot}", *fewer,
                          *([] if any(n == "drl_ec3" for n, _, _ in series) else ["DRL-EC3 not in that run"])])
        import json
        source = Path(str(cfg.replot)).with_suffix(".json")  # the redrawn run's own report, kept whole
        record = {"replot_of": {"csv": str(cfg.replot),
                                "report": json.loads(source.read_text()) if source.is_file() else None}}
        return draw(cfg, run_dir, start, reps, base, series + [("flight_bound", flight, [[None]] * len(flight))],
                    n_reps, note, record)
    learned = F.learned_policies(cfg, env_cfg, reps)
    policies, base = learned.policies, learned.base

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
    # the flight-aware bounds last (shipped for the paper preset's ranges; else a minute or two each):
    # every policy's numbers are in before the longest part starts
    flight = bounds_series(cfg, configs, len(reps)) if cfg.flight_bound else []
    series = [(p, [[v["coverage_score"] for v in vals] for vals in per_point[p]],
               [[v["fairness"] for v in vals] for vals in per_point[p]]) for p in policies]
    if bound:
        series.append(("upper_bound", bound, [[None] * len(b) for b in bound]))
    if flight:
        series.append(("flight_bound", flight, [[None] * len(b) for b in flight]))
    note = "" if learned.drl_ec3 else f"DRL-EC3 {learned.drl_ec3_status}"
    draw(cfg, run_dir, start, reps, base, series, len(reps), note, learned.record())


def bounds_series(cfg: DictConfig, configs: list, n_reps: int) -> list[list[float | None]]:
    """The flight-aware bound per range (one value for every replicate: it holds for every seed),
    shipped or cached under cache_dir; None where method=highs stopped short. A solve's log goes to
    the run folder's solver.log."""
    from uav_torchrl.baselines import solve_flight_bound

    opts = {"cache_dir": f"{cfg.cache_dir}/flight_bound", **OmegaConf.to_container(cfg.flight_bound_options, resolve=True)}
    out = []
    with solver_log(Path(F.run_dir_of_hydra()) / "solver.log"):
        for r, config in zip(cfg.ranges_zones, configs):
            try:  # the Lagrangian bound is certified at any time limit; only method=highs can stop short
                value = solve_flight_bound(config, **opts)["bound"]
                print(f"R_c={r:.2f} zones flight-aware upper bound={value:.3f}")
            except RuntimeError as exc:
                value = None
                print(f"R_c={r:.2f} zones flight-aware upper bound: left out, {exc}")
            out.append([value] * n_reps)
    return out


def draw(cfg: DictConfig, run_dir: str, start: float, reps: list[dict], base, series: list, n_reps: int, note: str,
         record: dict) -> None:
    """Plot the series [(method, per range the per-seed coverage, per range the fairness)], write the
    PNG, the CSV and the JSON; the legend and the note beside the axes, where they cover no data."""
    zone = base.zone_m
    rows, summary = [], {}
    plt = F.apply_style()
    fig, ax = plt.subplots(figsize=(8.4, 4.2))
    x = [float(r) for r in cfg.ranges_zones]
    for name, cov, fair in series:
        stats = [F.band(c, floor=0.0) for c in cov]  # a coverage score is never below 0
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
    ax.set_title(f"Fig. 2(a): coverage vs range, K={base.num_uavs}, {F.band_note(n_reps)}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), ncol=1, framealpha=0.9, borderaxespad=0.0)
    if note:
        ax.annotate(note, xy=(1.02, 0.0), xycoords="axes fraction", ha="left", va="bottom", fontsize=7,
                    annotation_clip=False)
    F.finish(run_dir, NAME, fig, rows, cfg, reps, start,
             columns=["method", "range_zones", "range_m", "coverage_mean", "coverage_ci_low", "coverage_ci_high", "n",
                      "fairness_mean", "per_seed"],
             env_config=base.to_dict(), **record, summary=summary)


main = F.figure_main(NAME, figure)


if __name__ == "__main__":
    run_or_exit(main)

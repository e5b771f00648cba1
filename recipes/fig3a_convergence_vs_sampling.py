"""Paper Fig. 3(a): convergence time vs sampling duration, the paper DQN and the navigator against the baselines (10 km/h).

    python recipes/fig3a_convergence_vs_sampling.py
    python recipes/fig3a_convergence_vs_sampling.py seeds=1 quick=true hydra.run.dir=/tmp/fig3a
    python recipes/fig3a_convergence_vs_sampling.py "checkpoints={dqn: [a.pt, b.pt, c.pt], navigator: nav.pt, drl_ec3: ec3.pt}"

Writes fig3a_convergence_vs_sampling.{png,csv,json}. CSV: one row per method and sampling
duration (figures.SWEEP_COLUMNS: dt_s, convergence_mean / ci_low / ci_high in s, the same in
steps, coverage_mean / ci, n, per-seed convergence times).
"""

from __future__ import annotations


from omegaconf import DictConfig

from uav_torchrl import figures as F
from uav_torchrl.cli import run_or_exit

NAME = "fig3a_convergence_vs_sampling"


def figure(cfg: DictConfig) -> None:
    start, run_dir, cfg, reps, env_cfg = F.setup(cfg)
    learned = F.learned_policies(cfg, env_cfg, reps)

    def factory(name):
        return lambda config, rep: F.policy_for(name, config, rep, learned)

    dts = [float(d) for d in cfg.dts_s]
    rows, summary = [], {}
    plt = F.apply_style()
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4))
    for name in learned.policies:
        results = F.sampling_sweep(factory(name), learned.base, dts, cfg.horizon_s, reps, label=name,
                                   speed_kmh=float(cfg.speed_kmh))
        r, stats = F.sweep_rows(name, dts, results)
        rows += r
        summary[name] = F.sweep_summary(dts, stats, cfg.horizon_s)
        F.plot_sweep(axes, dts, stats, F.series_style(name))
    F.label_sweep_axes(axes, cfg.horizon_s, f"Fig. 3(a): convergence vs sampling duration, {cfg.speed_kmh:g} km/h",
                       len(reps))
    note = "Silhouette image method of the paper: not reproducible (this simulator has no cameras)."
    if not learned.drl_ec3:
        note += f" DRL-EC3 {learned.drl_ec3_status}."
    fig.tight_layout()
    fig.text(0.01, -0.01, note, fontsize=7, va="top")
    F.finish(run_dir, NAME, fig, rows, cfg, reps, start, columns=F.SWEEP_COLUMNS,
             env_config=learned.base.to_dict(), **learned.record(), summary=summary)


main = F.figure_main(NAME, figure)


if __name__ == "__main__":
    run_or_exit(main)

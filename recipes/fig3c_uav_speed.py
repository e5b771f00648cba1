"""Paper Fig. 3(c): DQN convergence time vs sampling duration at five UAV speeds.

    python recipes/fig3c_uav_speed.py                      # one DQN per speed and seed (retrain=true)
    python recipes/fig3c_uav_speed.py retrain=false        # the 10 km/h DQN evaluated at every speed
    python recipes/fig3c_uav_speed.py seeds=1 quick=true hydra.run.dir=/tmp/fig3c

Writes fig3c_uav_speed.{png,csv,json}. CSV: figures.SWEEP_COLUMNS plus speed_kmh and
step_length_m_at_1s, one row per speed and sampling duration.
"""

from __future__ import annotations


from omegaconf import DictConfig, OmegaConf

from uav_torchrl import figures as F
from uav_torchrl.cli import run_or_exit

NAME = "fig3c_uav_speed"


def figure(cfg: DictConfig) -> None:
    start, run_dir, cfg, reps, env_cfg = F.setup(cfg)
    given = {f"{float(k):g}": v for k, v in
             (OmegaConf.to_container(cfg.checkpoints, resolve=True) if cfg.checkpoints is not None else {}).items()}
    dts = [float(d) for d in cfg.dts_s]
    base_overrides = F.env_overrides(env_cfg) + [str(o) for o in cfg.dqn.overrides]

    plt = F.apply_style()
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 4))
    rows, summary, ckpts = [], {}, {}
    shared = None
    if not cfg.retrain:
        shared = F.dqn_checkpoints(given.get(f"{float(cfg.speeds_kmh[0]):g}") or given.get("10"), base_overrides,
                                   reps, cfg.cache_dir)
    for i, v in enumerate(cfg.speeds_kmh):
        key = f"{float(v):g}"
        if cfg.retrain:
            overrides = [o for o in base_overrides if not o.startswith("env.speed_kmh=")] + [f"env.speed_kmh={float(v)}"]
            ckpts[key] = F.dqn_checkpoints(given.get(key), overrides, reps, cfg.cache_dir)
        else:
            ckpts[key] = shared
        base = F.base_env_config(cfg, ckpts[key][0])
        paths_v = ckpts[key]
        results = F.sampling_sweep(lambda config, rep: (F.load_dqn(paths_v[rep["index"]], config), config),
                                   base, dts, cfg.horizon_s, reps, label=f"{key} km/h", speed_kmh=float(v))
        r, stats = F.sweep_rows("dqn", dts, results, speed_kmh=float(v), step_length_m_at_1s=float(v) / 3.6)
        rows += r
        style = F.series_style(f"{key} km/h", index=i)
        style["label"] = f"{key} km/h"
        F.plot_sweep(axes, dts, stats, style)
        summary[key] = F.sweep_summary(dts, stats, cfg.horizon_s)
    mode = "one DQN per speed" if cfg.retrain else "10 km/h DQN at every speed"
    F.label_sweep_axes(axes, cfg.horizon_s, f"Fig. 3(c): DQN at five UAV speeds ({mode})", len(reps))
    fig.tight_layout()
    F.finish(run_dir, NAME, fig, rows, cfg, reps, start,
             columns=["speed_kmh", "step_length_m_at_1s", *F.SWEEP_COLUMNS],
             dqn_checkpoints=ckpts, summary=summary)


main = F.figure_main(NAME, figure)


if __name__ == "__main__":
    run_or_exit(main)

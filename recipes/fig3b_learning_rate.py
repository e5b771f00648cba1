"""Paper Fig. 3(b): DQN convergence time vs sampling duration for four learning rates.

    python recipes/fig3b_learning_rate.py
    python recipes/fig3b_learning_rate.py seeds=1 quick=true hydra.run.dir=/tmp/fig3b
    python recipes/fig3b_learning_rate.py 'checkpoints={0.001: [a.pt, b.pt, c.pt]}'

Writes fig3b_learning_rate.{png,csv,json}. CSV: figures.SWEEP_COLUMNS plus learning_rate, one
row per learning rate and sampling duration, then rows with series=learning_curve (epoch,
reward_mean, reward_ci_low, reward_ci_high).
"""

from __future__ import annotations


from omegaconf import DictConfig, OmegaConf

from uav_torchrl import figures as F
from uav_torchrl.cli import run_or_exit

NAME = "fig3b_learning_rate"


def learning_curve(paths: list[str]) -> tuple[list[float], list[dict]]:
    """Accumulated training reward per epoch (rounds of num_envs parallel episodes), band over seeds."""
    from uav_torchrl.checkpoint import load_checkpoint

    per = []
    for p in paths:
        ck = load_checkpoint(p)
        n, T = ck["cfg"]["collector"]["num_envs"], ck["env_config"]["episode_steps"]
        per.append({float(h["frames"] // (n * T) * n): float(h["episode_reward"]) for h in ck["history"]["train"]})
    epochs = sorted(set.intersection(*(set(c) for c in per))) if per else []
    return epochs, [F.band(c[e] for c in per) for e in epochs]


def figure(cfg: DictConfig) -> None:
    start, run_dir, cfg, reps, env_cfg = F.setup(cfg)
    given = {f"{float(k):g}": v for k, v in (OmegaConf.to_container(cfg.checkpoints, resolve=True) if cfg.checkpoints is not None else {}).items()}
    dts = [float(d) for d in cfg.dts_s]

    plt = F.apply_style()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    rows, summary, ckpts = [], {}, {}
    for i, lr in enumerate(cfg.learning_rates):
        key = f"{float(lr):g}"
        overrides = F.env_overrides(env_cfg) + [str(o) for o in cfg.dqn.overrides] + [f"optim.lr={float(lr)}"]
        ckpts[key] = F.dqn_checkpoints(given.get(key), overrides, reps, cfg.cache_dir)
        base = F.base_env_config(cfg, ckpts[key][0])
        results = F.sampling_sweep(lambda config, rep: (F.load_dqn(ckpts[key][rep["index"]], config), config),
                                   base, dts, cfg.horizon_s, reps, label=f"lr={key}", speed_kmh=float(cfg.speed_kmh))
        r, stats = F.sweep_rows("dqn", dts, results, learning_rate=float(lr))
        rows += [{**x, "series": "convergence"} for x in r]
        style = F.series_style(f"lr={key}", index=i)
        style["label"] = f"learning rate {key}"
        F.plot_sweep(axes, dts, stats, style)
        epochs, curve = learning_curve(ckpts[key])
        F.plot_band(axes[2], epochs, curve, {**style, "marker": None})
        rows += [{"series": "learning_curve", "method": "dqn", "learning_rate": float(lr), "epoch": e,
                  "reward_mean": s["mean"], "reward_ci_low": s["ci_low"], "reward_ci_high": s["ci_high"], "n": s["n"]}
                 for e, s in zip(epochs, curve)]
        summary[key] = {**F.sweep_summary(dts, stats, cfg.horizon_s),
                        "learning_curve_roughness": F.roughness([s["mean"] for s in curve]),
                        "final_reward": curve[-1]["mean"] if curve else None}
    F.label_sweep_axes(axes, cfg.horizon_s, f"Fig. 3(b): DQN, learning rates, {cfg.speed_kmh:g} km/h", len(reps))
    axes[2].set_xlabel("epoch (training episodes of one scenario)")
    axes[2].set_ylabel("accumulated reward per episode")
    axes[2].set_title("training curves of the same runs")
    axes[2].legend(loc="lower right")
    fig.tight_layout()
    columns = ["series", "learning_rate", *F.SWEEP_COLUMNS, "epoch", "reward_mean", "reward_ci_low", "reward_ci_high"]
    F.finish(run_dir, NAME, fig, rows, cfg, reps, start, columns=columns,
             dqn_checkpoints=ckpts, summary=summary)


main = F.figure_main(NAME, figure)


if __name__ == "__main__":
    run_or_exit(main)

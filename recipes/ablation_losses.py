"""Ablation: five value-based losses x two observation designs; learning curves and final coverage.

    python recipes/ablation_losses.py
    python recipes/ablation_losses.py seeds=1 quick=true hydra.run.dir=/tmp/ablation
    python recipes/ablation_losses.py losses=[dqn,qmix] observations=[map]

Writes ablation_losses.{png,csv,json}. CSV rows: series=learning_curve (loss, observation, frames,
epoch, mean, ci_low, ci_high, n) and series=final (loss, observation, coverage / fairness mean and
95 % interval, n, per-seed coverage).
"""

from __future__ import annotations


from omegaconf import DictConfig, OmegaConf

from uav_torchrl import figures as F
from uav_torchrl.cli import run_or_exit

NAME = "ablation_losses"
LOSS_LABELS = {"dqn": "DQN", "double_dqn": "Double DQN", "dueling_dqn": "Dueling DQN", "vdn": "VDN", "qmix": "QMIX"}
SHORT = {"dqn": "DQN", "double_dqn": "Double", "dueling_dqn": "Dueling", "vdn": "VDN", "qmix": "QMIX"}
COLUMNS = ["series", "loss", "observation", "frames", "epoch", "mean", "ci_low", "ci_high", "n",
           "coverage_mean", "coverage_ci_low", "coverage_ci_high", "fairness_mean", "fairness_ci_low",
           "fairness_ci_high", "per_seed_coverage"]


def train_curve(path: str) -> dict[int, float]:
    from uav_torchrl.checkpoint import load_checkpoint

    ck = load_checkpoint(path)
    return {int(h["frames"]): float(h["coverage_score"]) for h in ck["history"]["train"]}


def figure(cfg: DictConfig) -> None:
    start, run_dir, cfg, reps, env_cfg = F.setup(cfg)
    given = OmegaConf.to_container(cfg.checkpoints, resolve=True) if cfg.checkpoints is not None else {}
    env_ov = [o for o in F.env_overrides(env_cfg) if not o.startswith("env.observation=")]

    plt = F.apply_style()
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.3), gridspec_kw={"width_ratios": [1.4, 1]})
    rows, summary, ckpts = [], {}, {}
    bars = []
    for li, loss in enumerate(cfg.losses):
        for oi, obs in enumerate(cfg.observations):
            key = f"{loss}/{obs}"
            overrides = env_ov + [str(o) for o in cfg.dqn.overrides] + [f"loss={loss}", f"env.observation={obs}"]
            ckpts[key] = F.dqn_checkpoints(given.get(key), overrides, reps, cfg.cache_dir)
            config = F.base_env_config(cfg, ckpts[key][0])
            # (a) learning curve: coverage score of the training episodes, on the frames all seeds share
            curves = [train_curve(p) for p in ckpts[key]]
            frames = sorted(set.intersection(*(set(c) for c in curves)))
            stats = [F.band((c[f] for c in curves), floor=0.0) for f in frames]
            style = F.series_style(loss, index=li)
            style.update(color=F.PALETTE[li % len(F.PALETTE)], marker=None,
                         linestyle="-" if oi == 0 else "--", label=f"{LOSS_LABELS.get(loss, loss)}, {obs}")
            F.plot_band(ax1, frames, stats, style, band_alpha=0.12)
            rows += [{"series": "learning_curve", "loss": loss, "observation": obs, "frames": f,
                      "epoch": f / config.episode_steps, **s} for f, s in zip(frames, stats)]
            # (b) final greedy coverage on each replicate's held-out episodes
            finals = [F.evaluate(F.load_dqn(ckpts[key][rep["index"]], config), config, rep["eval_seeds"]) for rep in reps]
            cov, fair = (F.band((v[k] for v in finals), floor=0.0) for k in ("coverage_score", "fairness"))
            bars.append((key, cov, style))
            rows.append({"series": "final", "loss": loss, "observation": obs, "n": cov["n"],
                         "coverage_mean": cov["mean"], "coverage_ci_low": cov["ci_low"], "coverage_ci_high": cov["ci_high"],
                         "fairness_mean": fair["mean"], "fairness_ci_low": fair["ci_low"], "fairness_ci_high": fair["ci_high"],
                         "per_seed_coverage": ";".join(f"{v['coverage_score']:.4f}" for v in finals)})
            summary[key] = {"coverage": cov, "fairness": fair, "last_train_coverage": stats[-1]["mean"] if stats else None}
            print(f"{key:18s} final coverage {cov['mean']:.3f} [{cov['ci_low']:.3f}, {cov['ci_high']:.3f}]")
    ax1.set_xlabel("training frames (scenario-steps)")
    ax1.set_ylabel("coverage score of training episodes")
    ax1.set_title(f"(a) learning curves, {F.band_note(len(reps))}")
    ax1.legend(loc="upper left", ncol=2, fontsize=7)
    ax1.set_ylim(bottom=0)
    xs = list(range(len(bars)))
    for x, (key, cov, style) in zip(xs, bars):
        err = [[cov["mean"] - cov["ci_low"]], [cov["ci_high"] - cov["mean"]]] if cov["n"] > 1 else None
        ax2.bar(x, cov["mean"], yerr=err, capsize=3, color=style["color"], edgecolor="k", lw=0.6,
                hatch="" if style["linestyle"] == "-" else "//", alpha=0.85)
    ax2.set_xticks(xs, [f"{SHORT.get(k.split('/')[0], k)}\n{k.split('/')[1]}" for k, _, _ in bars], fontsize=7)
    ax2.set_ylabel("final coverage score (greedy, held-out)")
    ax2.set_title("(b) final coverage" + (", bars: 95 % t interval" if len(reps) > 1 else ", 1 seed (no interval)"))
    ax2.set_ylim(bottom=0)
    fig.tight_layout()
    F.finish(run_dir, NAME, fig, rows, cfg, reps, start, columns=COLUMNS,
             dqn_checkpoints=ckpts, summary=summary)


main = F.figure_main(NAME, figure)


if __name__ == "__main__":
    run_or_exit(main)

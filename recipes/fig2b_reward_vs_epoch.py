"""Paper Fig. 2(b): accumulated reward per epoch of the paper DQN and the navigator, mean over seeds
with 95 % bands, and the coverage score of their runs and the team navigator's (whose MAPPO history
records coverage, not reward).

    python recipes/fig2b_reward_vs_epoch.py
    python recipes/fig2b_reward_vs_epoch.py seeds=1 quick=true hydra.run.dir=/tmp/fig2b
    python recipes/fig2b_reward_vs_epoch.py checkpoint=[a.pt,b.pt,c.pt]     # histories of trained runs

Writes fig2b_reward_vs_epoch.{png,csv,json}. CSV: one row per method (dqn | navigator | team), series
(train_reward | train_coverage | eval_coverage) and epoch: method, series, epoch, frames, mean,
ci_low, ci_high, n. Each method's reward is its own training reward (the JSON's runs say which).
"""

from __future__ import annotations


from omegaconf import DictConfig

from uav_torchrl import figures as F
from uav_torchrl.cli import run_or_exit

NAME = "fig2b_reward_vs_epoch"


def per_epoch(hist: list[dict], key: str, num_envs: int, steps: int) -> dict[float, float]:
    """{epoch: value}: the k-th finished round of num_envs parallel episodes ends at epoch k * num_envs
    (entries without ``key`` skipped: the team navigator's history records coverage only)."""
    out = {}
    for h in hist:
        if key not in h:
            continue
        rounds = h["frames"] // (num_envs * steps)
        out[float(rounds * num_envs)] = float(h[key])
    return out


def curves_of(paths: list[str]) -> tuple[dict[str, list[dict[float, float]]], list[dict]]:
    """Per-seed {epoch: value} curves of the training histories in ``paths`` and what each run was."""
    from uav_torchrl.checkpoint import load_checkpoint

    curves: dict[str, list[dict[float, float]]] = {"train_reward": [], "train_coverage": [], "eval_coverage": []}
    meta = []
    for path in paths:
        ck = load_checkpoint(path)
        hist, steps = ck["history"], ck["env_config"]["episode_steps"]
        num_envs = ck["cfg"]["collector"]["num_envs"]
        curves["train_reward"].append(per_epoch(hist["train"], "episode_reward", num_envs, steps))
        curves["train_coverage"].append(per_epoch(hist["train"], "coverage_score", num_envs, steps))
        curves["eval_coverage"].append({h["frames"] / steps: float(h["coverage_score"]) for h in hist["eval"]})
        meta.append({"checkpoint": path, "num_envs": num_envs, "episode_steps": steps, "frames": ck["frames"],
                     "reward": ck["env_config"]["reward"], "lr": ck["cfg"]["optim"]["lr"]})
    return curves, meta


def figure(cfg: DictConfig) -> None:
    start, run_dir, cfg, reps, env_cfg = F.setup(cfg)
    overrides = F.env_overrides(env_cfg) + [str(o) for o in cfg.dqn.overrides]
    runs = {"dqn": F.dqn_checkpoints(cfg.checkpoints.dqn, overrides, reps, cfg.cache_dir)}
    if "navigator" in cfg.learned:
        runs["navigator"] = F.navigator_checkpoints(cfg, env_cfg, reps)[1]  # the training checkpoints (history)
    if "team" in cfg.learned:
        runs["team"] = F.team_checkpoints(cfg, env_cfg, reps)[1]

    rows, stats, meta = [], {}, {}
    for method, paths in runs.items():
        curves, meta[method] = curves_of(paths)
        for name, per_seed in curves.items():
            epochs = sorted(set.intersection(*(set(c) for c in per_seed))) if per_seed and all(per_seed) else []
            floor = 0.0 if "coverage" in name else None  # a reward may be negative, a coverage score not
            stats[method, name] = (epochs, [F.band((c[e] for c in per_seed), floor) for e in epochs])
            for e, s in zip(*stats[method, name]):
                rows.append({"method": method, "series": name, "epoch": e,
                             "frames": e * meta[method][0]["episode_steps"], **s})

    plt = F.apply_style()
    with_reward = [m for m in runs if stats[m, "train_reward"][0]]  # a reward panel each (the team's MAPPO logs none)
    fig, axes = plt.subplots(1, len(with_reward) + 1, figsize=(5 * (len(with_reward) + 1), 3.8))
    cov_ax = axes[-1]
    for ax, method, letter in zip(axes, with_reward, "ab"):  # each method's own training reward, on its own axis
        style = F.series_style(method)
        e, s = stats[method, "train_reward"]
        F.plot_band(ax, e, s, {**style, "label": f"{style['label']}, training episodes (epsilon-greedy)",
                               "marker": None})
        if method == "dqn" and e and e[-1] >= cfg.paper_knee_epoch:
            ax.axvline(cfg.paper_knee_epoch, color="0.4", ls=":", lw=1,
                       label=f"paper: flattens after ~{cfg.paper_knee_epoch}")
        ax.set_xlabel("epoch (training episodes of one scenario)")
        ax.set_ylabel(f"accumulated '{meta[method][0]['reward']}' reward per episode")
        title = "Fig. 2(b): " if letter == "a" else ""
        ax.set_title(f"({letter}) {title}{style['label']}, reward summed over {meta[method][0]['episode_steps']} slots\n"
                     f"{F.band_note(len(reps))}", fontsize=9)
        ax.legend(loc="lower right")
    for method in runs:
        style = F.series_style(method)
        explore = "sampled goals" if method == "team" else "epsilon-greedy"
        for name, what, marker, dash in (("train_coverage", f"training ({explore})", None, ":"),
                                         ("eval_coverage", "greedy, validation seeds", style["marker"], "-")):
            e, s = stats[method, name]
            if e:
                F.plot_band(cov_ax, e, s, {**style, "label": f"{style['label']}, {what}", "marker": marker,
                                           "linestyle": dash})
    cov_ax.set_xlabel("epoch (training episodes of one scenario)")
    cov_ax.set_ylabel("coverage score (mean $F_m/T$)")
    cov_ax.set_title(f"({'abc'[len(with_reward)]}) coverage score of the same runs")
    cov_ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()

    summary = {method: reward_summary(stats[method, "train_reward"], cfg.paper_knee_epoch) for method in with_reward}
    F.finish(run_dir, NAME, fig, rows, cfg, reps, start,
             columns=["method", "series", "epoch", "frames", "mean", "ci_low", "ci_high", "n"],
             dqn_checkpoints=runs["dqn"], navigator_checkpoints=runs.get("navigator"),
             team_checkpoints=runs.get("team"), runs=meta["dqn"], navigator_runs=meta.get("navigator"),
             team_runs=meta.get("team"), summary=summary)
    print(f"summary {summary}")


def reward_summary(curve: tuple[list[float], list[dict]], knee_epoch: float) -> dict:
    """The numbers behind the paper's claim: how much of the reward's gain is in by the knee epoch."""
    e, s = curve
    means = [x["mean"] for x in s]
    if len(means) < 2:
        return {}
    gain = means[-1] - means[0]
    knee = [m for ep, m in zip(e, means) if ep <= knee_epoch]
    return {
        "first_epoch": e[0], "last_epoch": e[-1], "reward_first": means[0], "reward_last": means[-1],
        "reward_at_knee": knee[-1] if knee else None,
        "fraction_of_gain_by_knee": (knee[-1] - means[0]) / gain if knee and gain else None,
        "monotone_violations": F.monotone_violations(means, True),
        "max_reward": max(means), "epoch_of_max": e[means.index(max(means))],
    }


main = F.figure_main(NAME, figure)


if __name__ == "__main__":
    run_or_exit(main)

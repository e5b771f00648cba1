"""Paper Fig. 2(c): UAV navigation: trajectories of the paper DQN, the navigator and the team navigator
on the floor plan, and distance from take-off and coverage over time next to the baselines.

    python recipes/fig2c_trajectory.py
    python recipes/fig2c_trajectory.py seeds=1 quick=true hydra.run.dir=/tmp/fig2c
    python recipes/fig2c_trajectory.py checkpoint=outputs/.../checkpoint.pt

Writes fig2c_trajectory.{png,csv,json}. CSV rows have a `panel` column:
- trajectory: method, seed, uav, step, time_s, x_m, y_m, distance_from_start_m, distance_from_origin_m
- distance / coverage: method, time_s, mean, ci_low, ci_high, n (mean over UAVs, band over replicates)
"""

from __future__ import annotations


from omegaconf import DictConfig

from uav_torchrl import figures as F
from uav_torchrl.cli import fail, run_or_exit

NAME = "fig2c_trajectory"
COLUMNS = ["panel", "method", "seed", "uav", "step", "time_s", "x_m", "y_m", "distance_from_start_m",
           "distance_from_origin_m", "mean", "ci_low", "ci_high", "n"]


def episode(policy, config, seed: int) -> dict:
    from uav_torchrl.envs import UAVNavigationEnv
    from uav_torchrl.evaluation import run_episode

    env = UAVNavigationEnv(config, num_envs=1, seed=seed)
    if hasattr(policy, "set_seed"):
        policy.set_seed(seed)
    out = run_episode(policy, env)
    pos = out["positions_m"][:, 0]  # [T + 1, K, 2]
    return {"positions_m": pos, "from_start_m": (pos - pos[0]).norm(dim=-1), "from_origin_m": pos.norm(dim=-1),
            "coverage": out["coverage_curve"][0], "coverage_score": float(out["coverage_score"][0]),
            "walls_m": _plan_walls(env)}


def _plan_walls(env):
    """The walls [W, 4] of scenario 0's plan (floorplan="generated": its row of [B, W, 4], NaN rows dropped)."""
    walls = env.walls_m.cpu()
    if walls.dim() == 3:
        walls = walls[0][~walls[0].isnan().any(-1)]
    return walls


def draw_trajectories(ax, plt, run: dict, config, t: list[float], title: str) -> None:
    """One episode's UAV paths on its floor plan: take-off triangles, final positions, base stations."""
    pos = run["positions_m"]
    for w in run["walls_m"]:
        ax.plot([w[0], w[2]], [w[1], w[3]], color="k", lw=2.5, solid_capstyle="butt")
    a = config.area_m
    ax.plot([0, a, a, 0, 0], [0, 0, a, a, 0], color="k", lw=1)
    cmap = plt.get_cmap("viridis")
    K = pos.shape[1]
    for k in range(K):
        c = cmap(k / max(1, K - 1))
        ax.plot(pos[:, k, 0], pos[:, k, 1], color=c, lw=1.1, alpha=0.9)
        ax.plot(pos[-1, k, 0], pos[-1, k, 1], marker="o", color=c, ms=3.5, mec="k", mew=0.4)
    ax.plot(pos[0, :, 0], pos[0, :, 1], "k^", ms=5, label="take-off (above the BSs)")
    ax.plot([], [], "o", color=cmap(0.5), mec="k", mew=0.4, label=f"position at t = {t[-1]:.0f} s")
    ax.scatter([0, a][: config.num_bs], [0, a][: config.num_bs], marker="s", s=60, color="#D55E00", zorder=5,
               label="base station")
    ax.set_xlim(-10, a + 10)
    ax.set_ylim(-10, a + 10)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{title}, K={K}, seed {run['seed']}\ncoverage score {run['coverage_score']:.3f}")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.15), ncol=2, fontsize=7)


def figure(cfg: DictConfig) -> None:
    start, run_dir, cfg, reps, env_cfg = F.setup(cfg)
    drawn = list(cfg.learned)  # one trajectory panel per learned policy
    if not drawn:
        fail("learned", drawn, "must name some of dqn, navigator and team")
    overrides = F.env_overrides(env_cfg) + [str(o) for o in cfg.dqn.overrides]
    ckpts = F.dqn_checkpoints(cfg.checkpoints.dqn, overrides, reps, cfg.cache_dir)
    config = F.base_env_config(cfg, ckpts[0])
    nav, _ = F.navigator_checkpoints(cfg, env_cfg, reps) if "navigator" in drawn else (None, None)
    team, _ = F.team_checkpoints(cfg, env_cfg, reps) if "team" in drawn else (None, None)
    learned = F.Learned(policies=drawn, base=config, dqn=ckpts, navigator=nav, navigator_runs=None, drl_ec3=None,
                        drl_ec3_status="not drawn", team=team)

    methods = [*drawn, *cfg.compare]
    runs: dict[str, list[dict]] = {m: [] for m in methods}
    for rep in reps:
        for m in methods:
            for seed in rep["eval_seeds"]:
                policy, econf = F.policy_for(m, config, {"index": rep["index"], "eval_seeds": [seed]}, learned)
                runs[m].append(episode(policy, econf, seed) | {"seed": seed, "rep": rep["index"]})
    dt = config.decision_interval_s
    steps = config.episode_steps
    t = [i * dt for i in range(steps + 1)]

    rows = []
    for m in drawn:  # the trajectories of replicate 0's first episode
        first = runs[m][0]
        pos = first["positions_m"]
        for k in range(pos.shape[1]):
            for i in range(pos.shape[0]):
                rows.append({"panel": "trajectory", "method": m, "seed": first["seed"], "uav": k, "step": i,
                             "time_s": t[i], "x_m": float(pos[i, k, 0]), "y_m": float(pos[i, k, 1]),
                             "distance_from_start_m": float(first["from_start_m"][i, k]),
                             "distance_from_origin_m": float(first["from_origin_m"][i, k])})
    curves = {}
    for m in methods:
        for panel, key in (("distance", "from_start_m"), ("coverage", "coverage")):
            per_rep = [r[key].mean(-1) if key == "from_start_m" else r[key] for r in runs[m]]  # [T + 1] each
            stats = [F.band((float(c[i]) for c in per_rep), floor=0.0) for i in range(steps + 1)]  # metres, fractions
            curves[(m, panel)] = stats
            rows += [{"panel": panel, "method": m, "time_s": t[i], **s} for i, s in enumerate(stats)]

    plt = F.apply_style()
    n = len(drawn)
    fig, axes = plt.subplots(1, n + 2, figsize=(4.7 * (n + 2), 4.3), gridspec_kw={"width_ratios": [1.05] * n + [1, 1]})
    letters = "abcdefg"
    for ax, m, letter in zip(axes, drawn, letters):
        draw_trajectories(ax, plt, runs[m][0], config, t, f"({letter}) {F.series_style(m)['label']}")
    axes = axes[n - 1:]  # axes[1], axes[2]: the distance and coverage panels
    for m in methods:
        style = F.series_style(m)
        style["marker"] = None
        F.plot_band(axes[1], t, curves[(m, "distance")], style)
        F.plot_band(axes[2], t, curves[(m, "coverage")], style)
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel("distance from take-off point (m), mean over UAVs")
    axes[1].set_title(f"({letters[n]}) distance from the take-off point\n{F.band_note(len(runs[drawn[0]]))}")
    axes[1].legend(loc="upper left")
    axes[2].set_xlabel("time (s)")
    axes[2].set_ylabel("covered fraction of zones")
    axes[2].set_title(f"({letters[n + 1]}) instantaneous coverage")
    axes[2].legend(loc="upper left")
    fig.tight_layout()

    summary = {m: {"final_distance_m": curves[(m, "distance")][-1]["mean"],
                   "coverage_score": sum(r["coverage_score"] for r in runs[m]) / len(runs[m])} for m in methods}
    F.finish(run_dir, NAME, fig, rows, cfg, reps, start, columns=COLUMNS,
             env_config=config.to_dict(), **learned.record(), summary=summary)
    print(f"summary {summary}")


main = F.figure_main(NAME, figure)


if __name__ == "__main__":
    run_or_exit(main)

"""Animate one greedy episode of a trained checkpoint: ``python recipes/render_episode.py checkpoint=PATH out=episode.gif``
(``still=trajectory.png`` also draws the whole trajectories of the episode as one picture).

The hall (walls, base stations), every UAV with the trail of its last ``trail`` slots, and the
covered fraction so far; written with matplotlib's FuncAnimation and PillowWriter. The episode is
the one ``recipes/evaluate.py`` plays for the same checkpoint, env and seed (evaluation.seeded_episode:
the env and the policy reseeded with ``seed``), so the score printed is evaluate's for that seed.
The UAVs are drawn above the base-station markers (they take off there), as white-edged dots.
"""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from uav_torchrl.cli import fail, integer, run_or_exit  # noqa: E402
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv  # noqa: E402
from uav_torchrl.evaluation import seeded_episode  # noqa: E402
from uav_torchrl.training import load_checkpoint, load_policy, register_configs  # noqa: E402

logging.getLogger("matplotlib.animation").setLevel(logging.WARNING)  # no INFO line per GIF on the screen
register_configs()  # the _env_fields_unset config: env.<field>=... without +


def check_inputs(cfg: DictConfig) -> None:
    """A one-line ValueError naming the key and the value for a bad option, before the episode."""
    if cfg.get("checkpoints") is not None:  # evaluate.py's key
        fail("checkpoints", cfg.checkpoints, "render_episode takes one checkpoint: write checkpoint=PATH")
    if cfg.get("seeds") is not None:
        fail("seeds", cfg.seeds, "render_episode draws one episode: write seed=S (100000.. are evaluate's seeds)")
    integer("seed", cfg.seed, 0)
    for key in ("every", "fps", "dpi"):
        integer(key, cfg[key], 1)
    integer("trail", cfg.trail, 0)
    for key, suffix in (("out", ".gif"), ("still", ".png")):
        value = cfg.get(key)
        if value is None:
            continue
        if not str(value).lower().endswith(suffix):
            fail(key, value, f"must be a {suffix} file")
        folder = Path(str(value)).parent
        if not folder.is_dir():
            fail(key, value, f"its folder {folder} does not exist")


def render(cfg: DictConfig) -> str:
    """Draw the episode; the line to print (its coverage score and the files written)."""
    torch.set_num_threads(1)
    check_inputs(cfg)
    ckpt = load_checkpoint(cfg.checkpoint)
    overrides = {k: v for k, v in OmegaConf.to_container(cfg.env or {}, resolve=True).items() if v is not None}
    config = UAVEnvConfig(**ckpt["env_config"]).replace(**overrides)
    env = UAVNavigationEnv(config, num_envs=1, seed=int(cfg.seed))
    policy = load_policy(cfg.checkpoint, env, search=int(cfg.search), weights=str(cfg.weights),
                         search_options=OmegaConf.to_container(cfg.search_options, resolve=True))
    episode = seeded_episode(policy, env, int(cfg.seed))
    positions = episode["positions_m"][:, 0].cpu()  # [T + 1, K, 2]
    coverage = episode["coverage_curve"][0].cpu()  # [T + 1]
    walls = env.walls_m.reshape(-1, 4).cpu()
    walls = walls[~walls.isnan().any(-1)]

    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    for x0, y0, x1, y1 in walls.tolist():
        ax.plot([x0, x1], [y0, y1], color="k", lw=2)
    bs = env.bs_xy_m.cpu()
    ax.scatter(bs[:, 0], bs[:, 1], marker="^", s=60, facecolors="none", edgecolors="tab:red", linewidths=1.2,
               label="base station", zorder=3)  # small, hollow and below the UAVs, which take off above it
    colours = plt.cm.tab20(torch.linspace(0, 1, config.num_uavs).numpy())
    trails = [ax.plot([], [], color=colours[k], lw=1, alpha=0.6)[0] for k in range(config.num_uavs)]
    dots = ax.scatter(positions[0, :, 0], positions[0, :, 1], s=30, c=colours, edgecolors="k", linewidths=0.4,
                      zorder=5, label="UAV", clip_on=False)
    margin = 0.04 * config.area_m  # the UAVs take off above the base stations in the corners: keep them in view
    ax.set_xlim(-margin, config.area_m + margin)
    ax.set_ylim(-margin, config.area_m + margin)
    ax.add_patch(plt.Rectangle((0, 0), config.area_m, config.area_m, fill=False, color="0.6", lw=0.8))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", fontsize=7)
    title = ax.set_title("")
    frames = list(range(0, positions.shape[0], int(cfg.every)))

    def draw(t: int):
        start = max(0, t - int(cfg.trail))
        for k, line in enumerate(trails):
            line.set_data(positions[start : t + 1, k, 0], positions[start : t + 1, k, 1])
        dots.set_offsets(positions[t])
        title.set_text(f"t = {t * config.decision_interval_s:.0f} s, {config.num_uavs} UAVs, covered now {coverage[t]:.2f}, "
                       f"score {episode['coverage_score'][0]:.3f} at the end")
        return [*trails, dots, title]

    FuncAnimation(fig, draw, frames=frames, blit=False).save(cfg.out, writer=PillowWriter(fps=int(cfg.fps)), dpi=int(cfg.dpi))
    if cfg.get("still"):  # the last slot with every UAV's whole trajectory
        cfg.trail = positions.shape[0]
        draw(positions.shape[0] - 1)
        fig.savefig(cfg.still, dpi=2 * int(cfg.dpi))
    plt.close(fig)
    score = float(episode["coverage_score"][0])
    return (f"coverage_score {score:.4f} (seed {int(cfg.seed)}); wrote {cfg.out}"
            + (f" and {cfg.still}" if cfg.get("still") else ""))


@hydra.main(config_path="../configs", config_name="render_episode", version_base="1.3")
def main(cfg: DictConfig) -> None:
    print(run_or_exit(render, cfg))


if __name__ == "__main__":
    run_or_exit(main)

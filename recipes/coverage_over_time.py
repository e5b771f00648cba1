"""Where the team navigator loses to the MILP planner: the covered fraction slot by slot.

    python recipes/coverage_over_time.py [--checkpoint checkpoints/team_navigator_paper_hall.pt]
        [--seeds 100000 100001 100002 100003 100004] [--milp-time-limit-s 60] [--out outputs/coverage_over_time]

Runs the team navigator (its trained weights and, with ``--fresh``, the same network with the
weights it was initialised with), the MILP planner and the breeder GA on the paper preset, one
greedy episode per seed (the seeds of the evaluator: every driver plays the same episode of a seed),
and writes coverage_over_time.csv (the mean covered fraction per slot and method),
coverage_over_time.json (the same, the score per method and the covered fraction averaged over
slots 0-99 and 100-199) and coverage_over_time.png.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import torch
from tqdm import tqdm

from uav_torchrl.baselines import make_baseline
from uav_torchrl.cli import ArgumentParser, fail, run_or_exit
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.evaluation import seeded_episode, solver_log
from uav_torchrl.jsonio import dump_json
from uav_torchrl.policies import load_policy

HALVES = ((0, 100), (100, 200))  # slots: the flight out of the corners, then the placement


def curves(make_policy, config: UAVEnvConfig, seeds: list[int], label: str) -> tuple[torch.Tensor, float]:
    """The covered fraction [len(seeds), T + 1] of one greedy episode per seed, and seconds per episode."""
    env = UAVNavigationEnv(config, num_envs=1, seed=seeds[0])
    policy = make_policy(env)
    rows, started = [], time.perf_counter()
    for seed in tqdm(seeds, desc=label, leave=False):
        with torch.no_grad():
            rows.append(seeded_episode(policy, env, seed)["coverage_curve"][0])
    return torch.stack(rows), (time.perf_counter() - started) / len(seeds)


def plot(mean: dict[str, torch.Tensor], path: Path, seeds: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, curve in mean.items():
        ax.plot(range(len(curve)), curve.numpy(), label=f"{name} ({float(curve[1:].mean()):.3f})")
    ax.axvline(100, color="0.7", lw=0.8, ls=":")
    ax.set_xlabel("slot (s)")
    ax.set_ylabel("covered fraction of the zones")
    ax.set_title(f"paper preset, mean of {seeds} seed{'s' if seeds > 1 else ''} (legend: coverage score)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    p = ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default="checkpoints/team_navigator_paper_hall.pt")
    p.add_argument("--seeds", type=int, nargs="+", default=[100000 + i for i in range(5)])
    p.add_argument("--milp-time-limit-s", type=float, default=60.0)
    p.add_argument("--fresh", action="store_true", help="also the team network with its initial weights")
    p.add_argument("--out", default="outputs/coverage_over_time")
    args = p.parse_args(argv)
    if not args.milp_time_limit_s > 0:
        fail("--milp-time-limit-s", args.milp_time_limit_s, "must be > 0")
    if not Path(args.checkpoint).is_file():
        fail("--checkpoint", args.checkpoint, "does not exist")
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = UAVEnvConfig.paper()
    methods = {"team navigator": lambda env: load_policy(args.checkpoint, env)}
    if args.fresh:
        methods["team navigator, fresh weights"] = lambda env: load_policy(args.checkpoint, env, weights="fresh")
    methods["MILP planner"] = lambda env: make_baseline("milp", env, time_limit_s=args.milp_time_limit_s)
    methods["breeder GA"] = lambda env: make_baseline("evolutionary", env)
    mean, record = {}, {"seeds": args.seeds, "checkpoint": args.checkpoint, "methods": {}}
    with solver_log(out / "solver.log"):
        for name, make in methods.items():
            rows, seconds = curves(make, config, args.seeds, name)
            mean[name] = rows.mean(0)
            record["methods"][name] = {
                "coverage_score": float(rows[:, 1:].mean()), "seconds_per_episode": seconds,
                **{f"covered_slots_{a}_{b - 1}": float(rows[:, 1 + a:1 + b].mean()) for a, b in HALVES},
                "final_covered": float(rows[:, -1].mean()),
            }
            print(f"{name}: " + ", ".join(f"{k} {v:.3f}" for k, v in record["methods"][name].items()))
    with open(out / "coverage_over_time.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["slot", *mean])
        for t in range(len(next(iter(mean.values())))):
            writer.writerow([t, *(f"{float(c[t]):.5f}" for c in mean.values())])
    record["mean_curve"] = {k: [round(float(x), 5) for x in v] for k, v in mean.items()}
    dump_json(record, out / "coverage_over_time.json")
    plot(mean, out / "coverage_over_time.png", len(args.seeds))
    print(f"-> {out}/coverage_over_time.png")


if __name__ == "__main__":
    run_or_exit(main)

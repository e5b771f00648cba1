"""Benchmark the full DQN loop (collect + buffer + updates): frames/s, updates/s, bytes per buffered frame, projected time.

    python recipes/bench_train.py                          # paper preset, shipped defaults, 12,800 frames
    python recipes/bench_train.py model=navigator          # the navigator's shipped training
    python recipes/bench_train.py model=team frames=6400 model.cell_stride=2   # the team navigator (MAPPO), Hydra overrides anywhere
    python recipes/bench_train.py frames=25600 num_threads=2
    python recipes/bench_train.py --num-workers 2          # MultiSyncCollector, 2 worker processes
    python recipes/bench_train.py --device cuda --compile  # GPU end to end, compiled update
    python recipes/bench_train.py loss=qmix env.observation=map     # any Hydra overrides

Runs ``uav_torchrl.training.train`` (the same loop as recipes/dqn_train.py) for a short budget with
logging and periodic evaluation off, and prints the TorchRL ``timeit`` breakdown and the projected
time to train the budget (default: the config's collector.total_frames) at the measured rates:
    projected = warm-up frames / collect-only rate + remaining frames / full-loop rate.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

from hydra import compose, initialize_config_dir

from uav_torchrl.cli import ArgumentParser, fail, keyvalue_argv, run_or_exit
from uav_torchrl.jsonio import dump_json, jsonable
from uav_torchrl.training import register_configs, train

CONFIGS = str(Path(__file__).resolve().parents[1] / "configs")


def _device_name(device: str) -> str:
    import platform

    import torch

    if str(device).startswith("cuda"):
        return torch.cuda.get_device_name(torch.device(device))
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"


def main(argv: list[str] | None = None) -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=12_800, help="frames to run after learning starts")
    parser.add_argument("--num-threads", type=int, default=None, help="torch.set_num_threads (default: the config's)")
    parser.add_argument("--num-workers", type=int, default=None, help="collector.num_workers (default: the config's)")
    parser.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: the config's)")
    parser.add_argument("--compile", action="store_true", help="compile=true (torch.compile of the update)")
    parser.add_argument("--budget", type=int, default=None,
                        help="frames to project the training time for (default: the config's collector.total_frames)")
    parser.add_argument("--out", default=None, help="JSON file for the row (default: outputs/bench_train/<model>_<time>.json)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. env=small loss=vdn")
    args = parser.parse_intermixed_args(keyvalue_argv(sys.argv[1:] if argv is None else argv, set(parser._option_string_actions)))
    if args.frames < 1:
        fail("frames", args.frames, "must be >= 1")

    register_configs()
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose("dqn_train", overrides=["logger=none", *args.overrides])
    starts = cfg.collector.learning_starts
    budget = args.budget if args.budget is not None else int(cfg.collector.total_frames)
    fpb = cfg.collector.frames_per_batch
    warm = -(-starts // fpb) * fpb  # the collect-only batches before the first update
    extra = [
        f"collector.total_frames={warm + args.frames}", "eval.every_frames=100000000", "eval.num_seeds=1",
        "eval.final_episodes=1", "checkpoint.every_frames=100000000",
    ]
    if args.num_threads is not None:
        extra.append(f"num_threads={args.num_threads}")
    if args.num_workers is not None:
        extra.append(f"collector.num_workers={args.num_workers}")
    if args.device is not None:
        extra.append(f"device={args.device}")
    if args.compile:
        extra.append("compile=true")
    with initialize_config_dir(config_dir=CONFIGS, version_base="1.3"):
        cfg = compose("dqn_train", overrides=["logger=none", *args.overrides, *extra])
    with tempfile.TemporaryDirectory() as run_dir:
        metrics = train(cfg, run_dir, progress=False)
    t = metrics["timers"]
    loop_s = metrics["train_time_s"]
    updates = metrics["updates"]
    collect_fps = metrics["frames"] / t["collect"]
    learn_frames = metrics["frames"] - warm
    # time per learning frame = the loop's time minus the warm-up batches' collection
    warm_s = warm / collect_fps
    per_frame = (loop_s - warm_s) / max(learn_frames, 1)
    projected = warm / collect_fps + (budget - warm) * per_frame
    row = {
        "env": f"K={cfg.env.num_uavs} Nt={cfg.env.num_antennas} obs={cfg.env.observation}",
        "loss": cfg.loss.name,
        "threads": cfg.num_threads,
        "num_workers": cfg.collector.num_workers,
        "device": cfg.device,
        "device_name": _device_name(cfg.device),
        "compile": cfg.compile,
        "num_envs": cfg.collector.num_envs,
        "frames_per_batch": fpb,
        **dict(zip(("updates_per_batch", "batch_size"), learner_batch(cfg))),
        "frames": metrics["frames"],
        "loop_frames_per_s": round(learn_frames / max(loop_s - warm_s, 1e-9), 1),
        "collect_frames_per_s": round(collect_fps, 1),
        "updates_per_s": round(updates / t.get("update", float("nan")), 1),
        "model": cfg.model.name,
        "budget_frames": budget,
        "projected_budget_min": round(projected / 60, 2),
        "buffer_bytes_per_frame": round(metrics.get("buffer_bytes_per_frame", float("nan")), 1),
        # the team navigator (model=team, loss=mappo): decisions are model.decision_every frames each
        **({"decisions_per_s": round(learn_frames / cfg.model.decision_every / max(loop_s - warm_s, 1e-9), 1)}
           if cfg.model.name == "team" else {}),
        "timers_s": {k: round(v, 2) for k, v in t.items()},
    }
    print(json.dumps(jsonable(row), indent=2))
    import time

    out = Path(args.out or f"outputs/bench_train/{row['model']}_{time.strftime('%Y%m%d-%H%M%S')}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    dump_json({**row, "overrides": args.overrides}, out)
    print(f"| {row['env']} | {row['loss']} | {row['threads']} | {row['num_workers']} | {row['device']} "
          f"| {row['num_envs']} | {fpb} | {row['updates_per_batch']} "
          f"| {row['loop_frames_per_s']} | {row['collect_frames_per_s']} | {row['updates_per_s']} | "
          f"{row['projected_budget_min']} |")


def learner_batch(cfg) -> tuple[int, int]:
    """(gradient steps per collected batch, samples per step) of the configured learner."""
    if cfg.loss.name == "goal_dqn":
        return int(cfg.loss.updates_per_batch), int(cfg.loss.batch_size)
    if cfg.loss.name == "mappo":  # loss.epochs passes over the batch's decisions, in minibatches
        decisions = cfg.collector.frames_per_batch // cfg.model.decision_every
        return int(cfg.loss.epochs) * decisions // int(cfg.loss.minibatch_size), int(cfg.loss.minibatch_size)
    return int(cfg.optim.num_updates), int(cfg.buffer.batch_size)


if __name__ == "__main__":
    os.environ.setdefault("RL_WARNINGS", "False")
    run_or_exit(main)

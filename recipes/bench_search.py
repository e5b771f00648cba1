"""Speed and score of per-decision search: ``python recipes/bench_search.py [candidates=[16,64]] [threads=[1,2]]``.

For each number of candidates M and torch thread count: one or more episodes of the team navigator
with ``search=M`` (uav_torchrl/search.py) on the paper hall (K = 32, one scenario at a time, as
``recipes/evaluate.py`` runs it), and the same with B scenarios searched at once (``batch``, the
training-side throughput: B x M rollouts in one env). Prints and saves seconds per episode, candidate
rollouts per second, simulated rollout scenario-slots per second and each episode's coverage score.

    checkpoint=PATH      team checkpoint (default checkpoints/team_navigator_paper_hall.pt)
    candidates=[16,64]   M values          threads=[1,2]     torch threads
    seeds=1              episodes per row (seeds seed_offset, seed_offset + 1, ...)
    seed_offset=100000   batch=4 (0: skip the batched rows)
    continuation=hold    horizons=[null]   temperature=0.1   (search options, uav_torchrl/search.py;
    value=learned        horizons=[null,2]: a row per horizon, rollouts to the end and cut at 2
                         decisions then the checkpoint's plan value, or value=rate: the rate held)
    out=outputs/bench_search/bench_search.json
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

from uav_torchrl.cli import keyvalue_argv

DEFAULT_CHECKPOINT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "checkpoints",
                                  "team_navigator_paper_hall.pt")


def fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT)
    p.add_argument("--candidates", type=int, nargs="+", default=[16, 64])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--seed-offset", type=int, default=100000)
    p.add_argument("--batch", type=int, default=4)
    p.add_argument("--continuation", default="hold")
    p.add_argument("--horizons", nargs="+", default=["null"])
    p.add_argument("--value", default="learned", choices=["learned", "rate"])
    p.add_argument("--temperature", type=float, default=0.1)
    p.add_argument("--out", default="outputs/bench_search/bench_search.json")
    args = p.parse_args(argv)
    args.horizons = [None if h in ("null", "None") else int(h) for h in args.horizons]
    if args.seeds < 1 or args.batch < 0 or min(args.candidates) < 1 or min(args.threads) < 1:
        fail("seeds, candidates and threads must be >= 1, batch >= 0")
    return args


def run(args, m: int, threads: int, batch: int, horizon: int | None) -> dict:
    """One row: ``args.seeds`` episodes of B = batch scenarios (1: evaluate's way) with M candidates."""
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.policies import load_policy

    torch.set_num_threads(threads)
    config = UAVEnvConfig.paper()
    options = {"temperature": args.temperature, "continuation": args.continuation, "horizon": horizon,
               "value": args.value}
    scores, seconds, rollouts, slots = [], [], 0, 0
    for i in range(args.seeds):
        env = UAVNavigationEnv(config, num_envs=batch, seed=args.seed_offset + i)
        policy = load_policy(args.checkpoint, env, search=m, search_options=options)
        policy.set_seed(args.seed_offset + i)
        start = time.perf_counter()
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.reset()
            for _ in range(config.episode_steps):
                td = env.step(policy(td))["next"]
        seconds.append(time.perf_counter() - start)
        scores.extend(td["coverage_score"].reshape(-1).tolist())
        counts = getattr(policy, "counts", {"rollouts": 0, "rollout_slots": 0})
        rollouts, slots = rollouts + counts["rollouts"], slots + counts["rollout_slots"]
    total = sum(seconds)
    return {"candidates": m, "horizon": horizon, "threads": threads, "batch": batch, "episodes": args.seeds * batch,
            "seconds_per_episode": total / (args.seeds * batch), "seconds_per_batch": total / args.seeds,
            "rollouts_per_s": rollouts / total, "rollout_slots_per_s": slots / total,
            "coverage_score": scores, "mean_coverage_score": sum(scores) / len(scores)}


def main(argv=None) -> None:
    args = parse(keyvalue_argv(sys.argv[1:] if argv is None else argv))
    from tqdm import tqdm

    from uav_torchrl.jsonio import dump_json

    rows_todo = [(m, t, 1, h) for m in args.candidates for h in args.horizons for t in args.threads]
    if args.batch > 1:
        rows_todo += [(m, t, args.batch, h) for m in args.candidates for h in args.horizons for t in args.threads]
    rows = []
    for m, t, b, h in tqdm(rows_todo, desc="bench_search", unit="row", file=sys.stderr):
        rows.append(run(args, m, t, b, h))
    print(f"{'M':>4} {'horizon':>7} {'threads':>7} {'B':>3} {'s/episode':>10} {'rollouts/s':>11} {'slots/s':>9} {'coverage':>9}")
    for r in rows:
        print(f"{r['candidates']:>4} {str(r['horizon']):>7} {r['threads']:>7} {r['batch']:>3} {r['seconds_per_episode']:>10.1f} "
              f"{r['rollouts_per_s']:>11.1f} {r['rollout_slots_per_s']:>9.0f} {r['mean_coverage_score']:>9.4f}")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    machine = {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
               "load_average": os.getloadavg()}
    dump_json({"rows": rows, "args": vars(args), "machine": machine}, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

"""Benchmark env.step on fixed floor plans against floorplan="generated" (one plan per scenario).

    python recipes/bench_floorplans.py                                  # paper_hall vs generated, B = 256
    python recipes/bench_floorplans.py --floorplans paper_hall maze generated --batch-size 64 --rounds 5

For each floor plan an env of ``--batch-size`` scenarios (paper preset otherwise, random actions)
is stepped ``--steps`` timed steps per round; rounds visit the plans in turn, so a ratio compares
steps taken under the same machine load. Also reports the time to build a generated env's pool
(plans + coverage tables, ``--plan-pool-size`` plans). Prints medians and ratios to the first plan
and writes every per-step time, the configs, package versions and the load average to ``--out``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from uav_torchrl.cli import ArgumentParser, fail, run_or_exit  # noqa: E402 (no torch: the thread variables come first)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--floorplans", nargs="+", default=["paper_hall", "generated"])
    p.add_argument("--batch-size", type=int, default=256, help="scenarios per env (B)")
    p.add_argument("--num-uavs", type=int, default=32)
    p.add_argument("--observation", default="rss", choices=["rss", "map", "local"])
    p.add_argument("--plan-pool-size", type=int, default=16)
    p.add_argument("--steps", type=int, default=8, help="timed steps per round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="outputs/bench_floorplans/bench_floorplans.json")
    args = p.parse_args(argv)
    for key in ("batch_size", "steps", "rounds", "threads", "plan_pool_size"):
        if getattr(args, key) < 1:
            fail(f"--{key.replace('_', '-')}", getattr(args, key), "must be >= 1")
    return args


ARGS = run_or_exit(parse_args)
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = str(ARGS.threads)

import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import tensordict  # noqa: E402
import torch  # noqa: E402
import torchrl  # noqa: E402
from tqdm import tqdm  # noqa: E402

from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv  # noqa: E402
from uav_torchrl.jsonio import dump_json  # noqa: E402
from uav_torchrl.world import generate  # noqa: E402


def main() -> None:
    torch.set_num_threads(ARGS.threads)
    configs = {
        fp: UAVEnvConfig.paper(floorplan=fp, num_uavs=ARGS.num_uavs, observation=ARGS.observation,
                               plan_pool_size=ARGS.plan_pool_size)
        for fp in ARGS.floorplans
    }
    build_s = {}
    envs = {}
    for fp, config in configs.items():
        generate.plan_pool.cache_clear()
        start = time.perf_counter()
        envs[fp] = UAVNavigationEnv(config, num_envs=ARGS.batch_size, seed=ARGS.seed)
        build_s[fp] = time.perf_counter() - start
    gen = torch.Generator().manual_seed(ARGS.seed)
    state = {fp: env.reset() for fp, env in envs.items()}
    times: dict[str, list[float]] = {fp: [] for fp in envs}
    for _ in tqdm(range(ARGS.rounds), desc="rounds"):
        for fp, env in envs.items():
            td = state[fp]
            for i in range(ARGS.warmup + ARGS.steps):
                td["agents", "action"] = torch.randint(0, env.config.num_actions, (ARGS.batch_size, ARGS.num_uavs), generator=gen)
                t0 = time.perf_counter()
                td = env.step(td)["next"]
                if i >= ARGS.warmup:
                    times[fp].append(time.perf_counter() - t0)
                td = td.clone()
            state[fp] = td
    median = {fp: statistics.median(v) for fp, v in times.items()}
    first = ARGS.floorplans[0]
    print(f"env.step, B = {ARGS.batch_size}, K = {ARGS.num_uavs}, observation = {ARGS.observation}, {ARGS.threads} thread(s)")
    print(f"{'floorplan':>12} {'ms/step':>9} {'scen-steps/s':>13} {'ratio':>7} {'env build s':>12}")
    for fp in ARGS.floorplans:
        print(f"{fp:>12} {median[fp] * 1e3:9.1f} {ARGS.batch_size / median[fp]:13.0f} {median[fp] / median[first]:7.3f} "
              f"{build_s[fp]:12.2f}")
    out = Path(ARGS.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    dump_json({
        "args": vars(ARGS),
        "configs": {fp: c.to_dict() for fp, c in configs.items()},
        "per_step_s": times, "median_step_s": median, "ratio_to_first": {fp: median[fp] / median[first] for fp in median},
        "env_build_s": build_s,
        "machine": {"load_average_at_end": os.getloadavg(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "torch": torch.__version__, "torchrl": torchrl.__version__, "tensordict": tensordict.__version__},
    }, out, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    run_or_exit(main)

"""Decision latency of the team navigator: ``python recipes/bench_team.py [checkpoint=PATH] [num_uavs=[16,32,48]]``.

For each team size K on the paper hall (one scenario, one torch thread): the time of one decision (the
team observation, the actor's forward and the one-after-another decoding of K goals) and of one slot
between decisions (the goals turned into moves), medians over ``repeats``. Without a checkpoint the
network has the shipped settings (configs/model/team.yaml) with fresh weights (the latency does not depend on the weights).
Writes outputs/bench_team/bench_team.json.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from uav_torchrl.cli import keyvalue_argv
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.policies import GoalPolicy
from uav_torchrl.jsonio import dump_json

TEAM_CONFIG = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "configs", "model", "team.yaml")


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def bench(num_uavs: int, checkpoint: str | None, repeats: int) -> dict:
    from omegaconf import OmegaConf

    from uav_torchrl.policies import load_policy
    from uav_torchrl.models.team import make_team_actor, team_settings

    config = UAVEnvConfig.paper(num_uavs=num_uavs)
    env = UAVNavigationEnv(config, seed=0)
    if checkpoint:
        policy = load_policy(checkpoint, env)
    else:  # the shipped settings (configs/model/team.yaml)
        model = OmegaConf.to_container(OmegaConf.load(TEAM_CONFIG)["model"])
        settings = team_settings(model)
        actor = make_team_actor(settings, log_prob=False).eval().requires_grad_(False)
        policy = GoalPolicy(actor, env, settings["decision_every"], settings["cell_stride"])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.step(policy(env.reset()))["next"]  # one slot flown: the policy's episode has started
        tracker = policy.tracker

        every = policy.decision_every

        def decide():  # the slot counted now completes a decision interval: a decision
            tracker.steps.fill_(every - 1.0)
            policy(td.clone())

        def fly():  # a slot between decisions: moves only
            tracker.steps.fill_(1.0)
            policy(td.clone())

        for _ in range(3):
            decide()
        decision_ms, slot_ms = _median_ms(decide, repeats), _median_ms(fly, repeats)
    return {"num_uavs": num_uavs, "decision_ms": decision_ms, "slot_ms": slot_ms,
            "per_slot_ms": (decision_ms + (every - 1) * slot_ms) / every, "decision_every": every}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=None, help="a team navigator checkpoint (default: fresh weights)")
    parser.add_argument("--num-uavs", type=int, nargs="+", default=[16, 32, 48])
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--out", default="outputs/bench_team")
    args = parser.parse_args(keyvalue_argv(sys.argv[1:] if argv is None else argv, set(parser._option_string_actions)))
    bad = [k for k in args.num_uavs if k < 1]
    if bad or args.repeats < 1:
        print(f"error: num_uavs={args.num_uavs} repeats={args.repeats}: must be positive integers", file=sys.stderr)
        sys.exit(2)
    if args.checkpoint and not os.path.isfile(args.checkpoint):
        print(f"error: checkpoint={args.checkpoint!r}: no such file", file=sys.stderr)
        sys.exit(2)
    torch.set_num_threads(1)
    rows = [bench(k, args.checkpoint, args.repeats) for k in args.num_uavs]
    print("| K | one decision (ms) | one slot between decisions (ms) | per slot, amortised (ms) |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['num_uavs']} | {r['decision_ms']:.1f} | {r['slot_ms']:.2f} | {r['per_slot_ms']:.2f} |")
    os.makedirs(args.out, exist_ok=True)
    dump_json({"rows": rows, "threads": 1, "load_average": os.getloadavg()}, os.path.join(args.out, "bench_team.json"))


if __name__ == "__main__":
    main()

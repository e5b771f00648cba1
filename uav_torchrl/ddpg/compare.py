"""DRL-EC3 against random and hover on the same seeds: ``python -m uav_torchrl.ddpg.compare CKPT [seeds=10]``.

Runs ``uav_torchrl.evaluation.evaluate_policy`` for the checkpoint's deterministic actor, the
uniform random continuous policy and "hover" (every UAV stays at its random take-off point) on the
same held-out seeds, in the checkpoint's env config, and prints a markdown table (mean and 95 % t
CI of the coverage score, fairness, metres flown per UAV). ``json=PATH`` writes the results;
``seeds=N seed_offset=S num_threads=T`` as in the recipes (``--seeds N`` works too).
"""

from __future__ import annotations

import sys

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from uav_torchrl.cli import ArgumentParser, fail, keyvalue_argv, run_or_exit
from uav_torchrl.baselines.policies import RandomContinuousPolicy
from uav_torchrl.policies import load_drl_ec3_policy
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.evaluation import evaluate_policy, interval_text
from uav_torchrl.jsonio import dump_json
from uav_torchrl.checkpoint import load_checkpoint


class HoverPolicy(TensorDictModuleBase):
    """Every UAV stays where it took off (fraction 0)."""

    in_keys = [("agents", "position_m")]
    out_keys = [("agents", "action")]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        shape = td.get(("agents", "position_m")).shape
        td.set(("agents", "action"), torch.zeros(shape, device=td.device))
        return td


def compare(checkpoint: str, seeds: list[int]) -> dict[str, dict]:
    config = UAVEnvConfig.paper(**load_checkpoint(checkpoint)["env_config"])
    env = UAVNavigationEnv(config, num_envs=1, seed=0)
    policies = {
        "drl_ec3": load_drl_ec3_policy(checkpoint, env),
        "random": RandomContinuousPolicy(env),
        "hover": HoverPolicy(),
    }
    return {name: evaluate_policy(p, config, seeds)["summary"] for name, p in policies.items()}


def main(argv: list[str] | None = None) -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint")
    parser.add_argument("--seeds", type=int, default=10, help="number of seeds (seed_offset + i)")
    parser.add_argument("--seed-offset", type=int, default=300000)
    parser.add_argument("--json", default=None)
    parser.add_argument("--num-threads", type=int, default=1, help="torch.set_num_threads")
    args = parser.parse_args(keyvalue_argv(sys.argv[1:] if argv is None else argv))
    if args.seeds < 1:
        fail("seeds", args.seeds, "must be >= 1")
    torch.set_num_threads(args.num_threads)
    seeds = [args.seed_offset + i for i in range(args.seeds)]
    result = compare(args.checkpoint, seeds)
    print(f"{len(seeds)} seeds {seeds[0]}..{seeds[-1]}, mean ± 95 % CI half width\n")
    print("| policy | coverage score | fairness | metres flown per UAV | crashes per UAV-step |")
    print("|---|---|---|---|---|")
    for name, s in result.items():
        cells = [interval_text(s[m]) for m in ("coverage_score", "fairness")]
        cells.append(f"{s['energy_m']['mean']:.0f}")
        cells.append(f"{s['crash_rate']['mean']:.3f}")
        print(f"| {name} | " + " | ".join(cells) + " |")
    if args.json:
        dump_json({"seeds": seeds, "summary": result}, args.json)


if __name__ == "__main__":
    run_or_exit(main)

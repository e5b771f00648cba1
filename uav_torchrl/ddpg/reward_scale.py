"""The DRL-EC3 reward's scale in a scenario: ``python -m uav_torchrl.ddpg.reward_scale``.

Prints, for the JSAC scenario (``configs/env/ec3.yaml``) and the paper hall (continuous moves,
the JSAC state and reward, ``wall_rule=clip``), the mean coverage term of the slot reward and the
wall / border contacts per slot under the uniform random continuous policy, with the penalty set to
0 so that the coverage term stands alone. docs/drl_ec3.md uses these numbers to carry the JSAC
scenario's penalty and reward scale over to the hall. ``num_envs=N seed=S`` (defaults 8, 0).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from uav_torchrl.cli import keyvalue_argv
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv

EC3_YAML = Path(__file__).resolve().parents[2] / "configs" / "env" / "ec3.yaml"


def scenarios() -> dict[str, UAVEnvConfig]:
    jsac = OmegaConf.to_container(OmegaConf.load(EC3_YAML))
    return {"JSAC scenario (env=ec3)": UAVEnvConfig.paper(**jsac),
            "paper hall": UAVEnvConfig.paper(action_mode="continuous", reward="drl_ec3", state="jsac", wall_rule="clip")}


def random_episode(config: UAVEnvConfig, num_envs: int, seed: int) -> dict[str, float]:
    """One episode of ``num_envs`` scenarios under uniform random moves: the mean over slots and
    scenarios of the per-UAV slot reward ("reward") and of the contacts per slot ("contacts")."""
    env = UAVNavigationEnv(config, num_envs=num_envs, seed=seed)
    torch.manual_seed(seed)
    td = env.reset()
    rewards, contacts = [], []
    for _ in range(config.episode_steps):
        td = env.rand_step(td)
        rewards.append(td["next", "agents", "reward"].mean())
        contacts.append(td["next", "agents", "crashed"].float().reshape(num_envs, -1).sum(1).mean())  # over UAVs
        td = td["next"]
    return {"reward": float(torch.stack(rewards).mean()), "contacts": float(torch.stack(contacts).mean())}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(keyvalue_argv(sys.argv[1:] if argv is None else argv))
    num_envs, seed = args.num_envs, args.seed
    torch.set_num_threads(1)
    print("| scenario | coverage term per slot (penalty 0) | contacts per slot | shipped penalty | penalty / coverage term |")
    print("|---|---|---|---|---|")
    for name, config in scenarios().items():
        m = random_episode(config.replace(ec3_border_penalty=0.0), num_envs, seed)
        p = config.ec3_border_penalty
        print(f"| {name} | {m['reward']:.4g} | {m['contacts']:.3g} | {p:g} | {p / m['reward']:.3g} |")


if __name__ == "__main__":
    main()

"""How far a planner's moves can be imitated: the breeder GA flies the paper preset, and each navigator
checkpoint only proposes a move at every slot (docs/training.md, "learning from the GA's flights").

    python recipes/planner_agreement.py checkpoints/navigator_paper_hall.pt [MORE.pt ...] [--scenarios 2] [--seed 400000]

Prints, per checkpoint, the share of the GA's moves (hovers left out) that its greedy policy also
picks, in slots 0-49 and 50-199; and the share of pairs of moving UAVs in the same zone that the GA
gives different moves (a move that depends on the GA's plan, not on what a UAV sees).
"""

from __future__ import annotations

import torch

from uav_torchrl.baselines import EvolutionaryPolicy
from uav_torchrl.cli import ArgumentParser, fail, run_or_exit
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
from uav_torchrl.policies import load_policy
from uav_torchrl.world import zone_of

HOVER = 0


def split_pairs(action: torch.Tensor, position_m: torch.Tensor, config: UAVEnvConfig) -> tuple[float, float]:
    """(pairs of moving UAVs sharing a zone with different moves, all such pairs): actions [B, K], positions [B, K, 2]."""
    column, row = zone_of(position_m, config.zone_m, config.grid_size)
    zone = row * config.grid_size + column  # [B, K]
    same = (zone[:, :, None] == zone[:, None, :]) & ~torch.eye(action.shape[1], dtype=torch.bool)
    moving = (action != HOVER)[:, :, None] & (action != HOVER)[:, None, :]
    pairs = same & moving
    return float((pairs & (action[:, :, None] != action[:, None, :])).sum()), float(pairs.sum())


def main(argv: list[str] | None = None) -> None:
    p = ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--scenarios", type=int, default=2)
    p.add_argument("--seed", type=int, default=400000)
    args = p.parse_args(argv)
    if args.scenarios < 1:
        fail("--scenarios", args.scenarios, "must be >= 1")
    torch.set_num_threads(1)
    config = UAVEnvConfig.paper().replace(observation="local", reward="marginal")
    env = UAVNavigationEnv(config, num_envs=args.scenarios, seed=args.seed)
    ga = EvolutionaryPolicy(env, seed=0)
    nets = {path: load_policy(path, env) for path in args.checkpoints}
    agree = {path: torch.zeros(2) for path in nets}
    moves, split = torch.zeros(2), torch.zeros(2)
    td = env.reset()
    with torch.no_grad():
        for t in range(config.episode_steps):
            action = ga(td.clone(False))["agents", "action"]
            block = int(t >= 50)
            moves[block] += float((action != HOVER).sum())
            for path, net in nets.items():
                proposed = net(td.clone(False))["agents", "action"]
                agree[path][block] += float(((proposed == action) & (action != HOVER)).sum())
            split += torch.tensor(split_pairs(action, td["agents", "position_m"], config))
            td.set(("agents", "action"), action)
            td = env.step_and_maybe_reset(td)[1]
    for path, hits in agree.items():
        share = hits / moves.clamp_min(1)
        print(f"{path}: agrees with {share[0]:.3f} of the GA's moves in slots 0-49, {share[1]:.3f} in 50-199")
    print(f"pairs of moving UAVs in one zone with different GA moves: {split[0] / split[1].clamp_min(1):.3f} "
          f"(of {int(split[1])} pairs)")


if __name__ == "__main__":
    run_or_exit(main)

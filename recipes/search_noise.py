"""How much of the search's gain is real: ``python recipes/search_noise.py [checkpoint=PATH] [draws=3]``.

The winner's curse of per-decision search (uav_torchrl/search.py). At every decision of an episode
of the team navigator with search (M candidates, hold), the same M candidates are scored by rollouts
on ``draws`` independent random streams (fading, start of the rollouts' streams). Stream 0 picks the
winner, as the search does; the other streams re-score it. Printed and saved, over all decisions:

- the gain the search sees: stream 0's score of its winner minus stream 0's score of the greedy
  candidate (what the self-improvement learner's ``train/search_gain`` logs);
- the gain that is real: the other streams' score of that winner minus their score of the greedy
  candidate (an unbiased estimate of what playing the winner adds);
- the correlation, over candidates, of two streams' scores minus the greedy candidate's: how far one
  rollout ranks candidates as another would;
- how often the winner is the greedy candidate.

    checkpoint=PATH   team checkpoint (default checkpoints/team_navigator_paper_hall.pt)
    candidates=16     draws=3    seeds=4    seed_offset=400000 (validation seeds)    weights=trained|fresh
    out=outputs/search_noise/search_noise.json
"""

from __future__ import annotations

import argparse
import os
import sys

from uav_torchrl.cli import keyvalue_argv

DEFAULT_CHECKPOINT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "checkpoints",
                                  "team_navigator_paper_hall.pt")


def parse(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=DEFAULT_CHECKPOINT)
    p.add_argument("--candidates", type=int, default=16)
    p.add_argument("--draws", type=int, default=3)
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--seed-offset", type=int, default=400000)
    p.add_argument("--weights", default="trained", choices=["trained", "fresh"])
    p.add_argument("--out", default="outputs/search_noise/search_noise.json")
    args = p.parse_args(argv)
    if args.candidates < 2 or args.draws < 2 or args.seeds < 1:
        print("error: candidates and draws must be >= 2, seeds >= 1", file=sys.stderr)
        sys.exit(2)
    return args


def main(argv=None) -> None:
    args = parse(keyvalue_argv(sys.argv[1:] if argv is None else argv))
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    from tqdm import tqdm

    from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv
    from uav_torchrl.jsonio import dump_json
    from uav_torchrl.policies import load_policy
    from uav_torchrl.search import candidates, score_candidates

    torch.set_num_threads(1)
    config = UAVEnvConfig.paper()
    rows = []  # one per decision: scores [draws, M]

    def score_all(policy, sub, td):
        goals = candidates(policy.goal_policy, sub, args.candidates, policy.temperature, policy._rng)  # [1, M, K]
        scores = torch.cat([score_candidates(policy.goal_policy, policy.rollouts, policy.tracker, td, goals, policy._rng,
                                             policy.decision_every)[0] for _ in range(args.draws)])  # [draws, M]
        rows.append(scores)
        return goals[0, int(scores[0].argmax())][None]

    for i in tqdm(range(args.seeds), desc="search_noise", unit="episode", file=sys.stderr):
        env = UAVNavigationEnv(config, num_envs=1, seed=args.seed_offset + i)
        policy = load_policy(args.checkpoint, env, search=args.candidates, weights=args.weights)
        policy.choose = lambda sub, td, p=policy: score_all(p, sub, td)
        policy.set_seed(args.seed_offset + i)
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.reset()
            for _ in range(config.episode_steps):
                td = env.step(policy(td))["next"]

    s = torch.stack(rows)  # [N, draws, M]
    rel = s - s[:, :, :1]  # minus the greedy candidate
    winner = s[:, 0].argmax(-1)  # stream 0 picks
    seen = rel[:, 0].gather(1, winner[:, None])[:, 0]
    real = rel[:, 1:].gather(2, winner[:, None, None].expand(-1, args.draws - 1, 1))[..., 0].mean(-1)
    a, b = rel[:, 0, 1:], rel[:, 1, 1:]  # two streams, the non-greedy candidates
    a, b = a - a.mean(-1, keepdim=True), b - b.mean(-1, keepdim=True)
    corr = (a * b).sum(-1) / (a.norm(dim=-1) * b.norm(dim=-1)).clamp_min(1e-12)
    best_real = rel[:, 1:].mean(1).amax(-1)  # the best candidate by the held-out streams (an upper view)
    result = {"decisions": len(rows), "gain_seen": float(seen.mean()), "gain_real": float(real.mean()),
              "gain_real_se": float(real.std() / len(rows) ** 0.5),
              "winner_is_greedy": float((winner == 0).float().mean()),
              "rank_correlation_mean": float(corr.mean()), "best_by_held_out_streams": float(best_real.mean()),
              "score_spread": float(rel[:, 0].std(-1).mean())}
    for k, v in result.items():
        print(f"{k:>26}: {v:.5f}" if isinstance(v, float) else f"{k:>26}: {v}")
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    dump_json({"result": result, "args": vars(args), "scores": s.tolist()}, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

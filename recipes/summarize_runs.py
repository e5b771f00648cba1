"""Summarise finished training runs as the README's markdown table.

    python recipes/summarize_runs.py outputs/paper_table

Reads every <folder>/*/metrics.json (written by recipes/dqn_train.py) and prints one row per
(policy, loss, observation): mean ± sample standard deviation over the training seeds found. The
policy is named as recipes/evaluate.py names it: ``dqn`` (the paper's network), ``navigator`` (the
per-UAV navigator) or ``team`` (the team navigator), from the run's config.yaml (model.name).
"""

from __future__ import annotations

import collections
import json
import statistics
from pathlib import Path

import yaml

from uav_torchrl.cli import ArgumentParser, fail, run_or_exit

LOSS_ORDER = ["dqn", "double_dqn", "dueling_dqn", "vdn", "qmix", "mappo", "goal_dqn"]
POLICY_ORDER = ["dqn", "navigator", "team"]


def policy_of(run: Path, metrics: dict) -> str:
    """``team``, ``navigator`` or ``dqn``: the run's model (its config.yaml's model.name; without one,
    a team loop's metrics.json counts ``decisions``)."""
    config = run / "config.yaml"
    name = (yaml.safe_load(config.read_text()) or {}).get("model", {}).get("name") if config.is_file() else None
    if name is None:
        return "team" if "decisions" in metrics else "dqn"
    return {"team": "team", "navigator": "navigator"}.get(str(name), "dqn")


def _fmt(values: list[float | None], digits: int) -> str:
    values = [float(v) for v in values if v is not None]  # a metric metrics.json holds as null is left out
    if not values:
        return "n/a"
    if len(values) == 1:
        return f"{values[0]:.{digits}f} (n = 1)"
    return f"{statistics.mean(values):.{digits}f} ± {statistics.stdev(values):.{digits}f}"


def summarize(folder: Path) -> str:
    runs = collections.defaultdict(list)
    for path in sorted(folder.glob("*/metrics.json")):
        metrics = json.loads(path.read_text())
        runs[(policy_of(path.parent, metrics), metrics["loss"], metrics["observation"])].append(metrics)
    if not runs:
        fail("folder", str(folder), "no */metrics.json under it (one sub-folder per run of recipes/dqn_train.py)")
    rows = [
        "| policy | loss | observation | seeds | coverage score | fairness | episode team reward | crash rate | train time |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rank = {name: i for i, name in enumerate(LOSS_ORDER)}
    order = {name: i for i, name in enumerate(POLICY_ORDER)}
    for policy, loss, obs in sorted(runs, key=lambda k: (order[k[0]], k[2] != "rss", rank.get(k[1], len(rank)), k[1])):
        ms = runs[(policy, loss, obs)]
        col = lambda key: [m.get(key) for m in ms]  # noqa: E731
        rows.append(
            f"| {policy} | {loss} | {obs} | {','.join(str(m['seed']) for m in ms)} | {_fmt(col('coverage_score'), 3)} "
            f"| {_fmt(col('fairness'), 3)} | {_fmt(col('episode_reward'), 0)} | {_fmt(col('crash_rate'), 2)} "
            f"| {_fmt(col('train_time_s'), 0)} s |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="folder holding one sub-folder per run")
    print(summarize(parser.parse_args(argv).folder))


if __name__ == "__main__":
    run_or_exit(main)

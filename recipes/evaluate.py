"""Evaluate baselines (and trained policies) on the same held-out seeds; write CSV, JSON, Markdown and a plot.

    python recipes/evaluate.py policies=[random,greedy,lloyd,evolutionary,frontier,milp] seeds=5
    python recipes/evaluate.py policies=[team,lloyd] 'checkpoints={team: checkpoints/team_navigator_paper_hall.pt}'
    python recipes/evaluate.py policies=[lloyd,dqn] 'checkpoints={dqn: outputs/.../checkpoint.pt}' env=small
    python recipes/evaluate.py policies=[drl_ec3] 'checkpoints={drl_ec3: PATH}' env=ec3 env.num_uavs=5

The learned policies are named by what their checkpoint holds (evaluation.checkpoint_kind): ``team``
the team navigator (``dqn_train.py model=team``), ``dqn`` a Q-network (the paper's DQN, the
per-UAV navigator), ``drl_ec3`` DDPG; a checkpoint given under another name is refused.

episode_reward is the env's reward of the evaluated config (env.reward; the paper preset's is the
paper's alpha * SINR): it is reported as episode_reward_<env.reward>, and next to it each checkpoint's
own training reward (its metrics.json) where there is one.

A trained policy runs with its checkpoint's inputs (observation, views, actions:
evaluation.POLICY_INPUTS) unless the command line sets them. A bad input is one line and exit
code 2 before any episode; the flight-aware bound of a built-in preset is shipped (no solve).
Outputs go to the Hydra run folder (printed at the end).
"""

from __future__ import annotations

import csv
import json
import math
import platform
import sys
import time
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path

import hydra
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402
from tqdm import tqdm  # noqa: E402

from uav_torchrl.baselines import BASELINES, coverage_upper_bound, make_baseline, solve_flight_bound  # noqa: E402
from uav_torchrl.cli import check_options, checked_env_config, fail, integer, run_or_exit  # noqa: E402
from uav_torchrl.envs import UAVEnvConfig, UAVNavigationEnv  # noqa: E402
from uav_torchrl.evaluation import (  # noqa: E402
    METRIC_LABELS,
    METRICS,
    NON_NEGATIVE,
    POLICY_INPUTS,
    checkpoint_kind,
    evaluate_policy,
    interval_text,
    policy_config,
    solver_log,
    summarize,
)
from uav_torchrl.figures.outputs import sha256_of  # noqa: E402
from uav_torchrl.jsonio import dump_json  # noqa: E402
from uav_torchrl.training.hydra_configs import register_configs  # noqa: E402


LEARNED = {"dqn": "recipes/dqn_train.py (model=paper or model=navigator)", "team": "recipes/dqn_train.py model=team",
           "drl_ec3": "recipes/ddpg_ec3_train.py"}
KIND_WORDS = {"dqn": "DQN (Q-network)", "team": "team navigator", "drl_ec3": "DRL-EC3 (DDPG)"}


def explicit_env_fields(overrides: Sequence[str]) -> set[str]:
    """The env fields set one by one on the command line (``env.observation=rss``; not a preset's)."""
    keys = (o.lstrip("+~").split("=", 1)[0] for o in overrides)
    return {k[len("env."):] for k in keys if k.startswith("env.")}


def policy_names(value) -> list[str]:
    """``policies`` as a list of names: ``policies=lloyd`` (one name) is ``[lloyd]``, not its letters."""
    if value is None:
        return []
    if isinstance(value, str):
        return [value]
    return [str(v) for v in value]


def kind_of(path: str) -> str | None:
    """checkpoint_kind of the checkpoint at ``path``; None when it is not one."""
    from uav_torchrl.training import load_checkpoint

    try:
        return checkpoint_kind(load_checkpoint(path))
    except ValueError:
        return None


def checkpoint_paths(value, policies: Sequence[str]) -> dict[str, str]:
    """``checkpoints`` as {learned policy: path}, or a one-line ValueError: a mapping of single paths,
    each key a learned policy named in ``policies``."""
    if value is None:
        return {}
    if isinstance(value, str):
        name = kind_of(value) or next((p for p in policies if p in LEARNED), "team")
        fail("checkpoints", value, f"must be a mapping {{policy: PATH}}: write policies=[{name}] "
             f"'checkpoints={{{name}: {value}}}'")
    if not isinstance(value, dict):
        fail("checkpoints", value, "must be a mapping {policy: PATH}, e.g. 'checkpoints={team: PATH}'")
    paths = {}
    for name, path in value.items():
        if path is None:
            continue
        if name not in LEARNED:
            fail(f"checkpoints.{name}", path, f"not a learned policy; checkpoints takes {sorted(LEARNED)}")
        if not isinstance(path, str):
            fail(f"checkpoints.{name}", path, "must be one path (evaluate takes one checkpoint per policy)")
        if name not in policies:
            fail(f"checkpoints.{name}", path, f"{name} is not in policies={list(policies)}: add it, or drop the checkpoint")
        paths[str(name)] = path
    return paths


def check_run_options(cfg: DictConfig) -> None:
    """num_threads, level, device and the two bound switches, or a one-line ValueError naming the key."""
    integer("num_threads", cfg.num_threads, 1)
    try:
        level = float(cfg.level)
    except (TypeError, ValueError):
        fail("level", cfg.level, "must be a number in (0, 1)")
    if not 0 < level < 1:
        fail("level", cfg.level, "must lie in (0, 1)")
    try:
        device = torch.device(str(cfg.device))
    except RuntimeError:
        fail("device", cfg.device, "not a torch device (cpu, cuda, cuda:0, ...)")
    if device.type == "cuda" and not torch.cuda.is_available():
        fail("device", cfg.device, "CUDA is not available on this machine")
    for key in ("upper_bound", "flight_bound"):
        if not isinstance(cfg[key], bool):
            fail(key, cfg[key], "must be true or false")


def checked_inputs(cfg: DictConfig, overrides: Sequence[str] = ()
                   ) -> tuple[UAVEnvConfig, list[int], dict[str, UAVEnvConfig], dict[str, str]]:
    """(the env config, the seeds, {policy: the env config it is evaluated in}, {learned policy:
    checkpoint path}), or a one-line
    ValueError naming the key and the value. A learned policy runs with its checkpoint's inputs
    (evaluation.POLICY_INPUTS) unless ``overrides`` (the command line) set them."""
    if cfg.get("checkpoint") is not None:  # render_episode.py's key
        name = kind_of(str(cfg.checkpoint)) or "team"
        fail("checkpoint", cfg.checkpoint, f"evaluate takes one checkpoint per policy: write policies=[{name}] "
             f"'checkpoints={{{name}: {cfg.checkpoint}}}'")
    check_run_options(cfg)
    if cfg.get("seed") is not None:
        fail("seed", cfg.seed, f"evaluate runs seeds={cfg.seeds} episodes from seed_offset={cfg.seed_offset}: "
             f"write seed_offset={cfg.seed} seeds=1 for that one seed")
    config = checked_env_config(OmegaConf.to_container(cfg.env, resolve=True))
    seeds = integer("seeds", cfg.seeds, 1)
    policies = policy_names(cfg.policies)
    allowed = sorted(set(BASELINES) | set(LEARNED))
    if not policies:
        fail("policies", policies, f"name at least one of {allowed}")
    for name in policies:
        if name not in allowed:
            fail("policies", policies, f"unknown policy {name!r}; allowed: {allowed}")
    if len(set(policies)) < len(policies):
        fail("policies", policies, "names a policy twice")
    given = cfg.get("checkpoints")
    paths = checkpoint_paths(OmegaConf.to_container(given, resolve=True) if OmegaConf.is_config(given) else given, policies)
    check_options("upper_bound_options", OmegaConf.to_container(cfg.upper_bound_options), coverage_upper_bound)
    check_options("flight_bound_options", OmegaConf.to_container(cfg.flight_bound_options), solve_flight_bound)
    options = baseline_options(cfg)
    if not isinstance(options, dict):
        fail("baseline_options", options, "must be a mapping {policy: {option: value}}")
    for name in set(policies) & set(options):
        check_options(f"baseline_options.{name}", options[name], BASELINES[name])
    explicit = explicit_env_fields(overrides)
    configs = {}
    for name in policies:
        if name not in LEARNED:
            configs[name] = config
            continue
        path = paths.get(name)
        if not path:
            fail(f"checkpoints.{name}", path, f"policies contains {name}: pass 'checkpoints={{{name}: PATH}}' "
                 f"(a checkpoint written by {LEARNED[name]})")
        from uav_torchrl.checkpoint import load_checkpoint

        try:
            ckpt = load_checkpoint(path)
        except ValueError as exc:
            fail(f"checkpoints.{name}", path, str(exc))
        kind = checkpoint_kind(ckpt)
        if kind != name:
            fail(f"checkpoints.{name}", path, f"a {KIND_WORDS[kind]} checkpoint, not a {KIND_WORDS[name]} one: "
                 f"name it {kind}: policies=[{kind}] 'checkpoints={{{kind}: PATH}}'")
        configs[name] = policy_config(config, ckpt["env_config"], POLICY_INPUTS[name], explicit)
    offset = integer("seed_offset", cfg.seed_offset, 0)
    return config, [offset + i for i in range(seeds)], configs, paths


def make_policy(name: str, env: UAVNavigationEnv, cfg: DictConfig, paths: dict[str, str]):
    """A baseline from the registry, or a trained policy loaded from ``paths[name]`` (checkpoint_paths)."""
    if name in LEARNED:
        from uav_torchrl.policies import load_policy

        try:  # a team navigator's options: search over M candidates per decision, fresh weights
            return load_policy(paths[name], env, search=int(cfg.get("search", 1)),
                               weights=str(cfg.get("weights", "trained")),
                               search_options=OmegaConf.to_container(cfg.search_options, resolve=True)
                               if cfg.get("search_options") is not None else None)
        except ValueError as exc:
            fail(f"checkpoints.{name}", paths[name], str(exc))
    return make_baseline(name, env, **baseline_options(cfg).get(name, {}))


def baseline_options(cfg: DictConfig):
    """cfg.baseline_options as a plain container ({} when unset)."""
    value = cfg.get("baseline_options")
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else ({} if value is None else value)


def training_record(path: str) -> dict:
    """The checkpoint's sha256 and training reward: its env.reward and the final episode_reward of its metrics.json."""
    from uav_torchrl.checkpoint import load_checkpoint

    file = Path(path) / "checkpoint.pt" if Path(path).is_dir() else Path(path)  # a run folder: its checkpoint.pt
    record = {"path": path, "sha256": sha256_of(file), "training_reward": load_checkpoint(path)["env_config"]["reward"]}
    metrics = file.parent / "metrics.json"
    if metrics.is_file():
        m = json.loads(metrics.read_text())
        record["training_metrics"] = str(metrics)
        record["training_episode_reward"] = m.get("episode_reward")
        record["training_coverage_score"] = m.get("coverage_score")
    return record


def training_line(name: str, record: dict, here: float, reward_key: str) -> str:
    """What a learned policy scores here against its training reward (its metrics.json, when there is one)."""
    line = (f"{name}: {reward_key} = {here:.4g} here; it was trained with env.reward={record['training_reward']!r}")
    if record.get("training_episode_reward") is None:
        return line + f" (no metrics.json next to {record['path']})"
    return line + f", episode_reward = {record['training_episode_reward']:.4g} in {record['training_metrics']}"


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("uav_torchrl", "torch", "torchrl", "tensordict", "hydra-core", "numpy", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


STATIC_LABEL = "static greedy placement (ignores flight)"
FLIGHT_LABEL = "flight-aware upper bound (LP)"


def markdown_table(summary: dict, bound: dict | None, level: float, flight: dict | None = None) -> str:
    cols = ["coverage_score", "fairness", "mean_sinr_db", "crash_rate", "energy_m", "convergence_time_s"]
    pct = int(round(level * 100))
    head = "| policy | " + " | ".join(f"{c} (mean ± {pct} % CI)" for c in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    for name, stats in summary.items():
        cells = []
        for c in cols:
            cells.append(interval_text(stats[c], 3 if c in ("coverage_score", "fairness", "crash_rate") else 1))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    if bound is not None:
        lines.append(f"| {STATIC_LABEL} | {bound['coverage_score']:.3f} |" + " |" * (len(cols) - 1))
    if flight is not None:
        lines.append(f"| {FLIGHT_LABEL} | {flight['bound']:.3f} |" + " |" * (len(cols) - 1))
        lines += ["", f"| policy | coverage_score as % of the {FLIGHT_LABEL} ({flight['bound']:.3f}) |", "|---|---|"]
        lines += [f"| {name} | {100 * stats['coverage_score']['mean'] / flight['bound']:.1f} % |"
                  for name, stats in summary.items()]
        if bound is not None:
            lines.append(f"| {STATIC_LABEL} | {100 * bound['coverage_score'] / flight['bound']:.1f} % |")
    return "\n".join(lines) + "\n"


PLOTTED = [m for m in METRICS if m != "convergence_steps"]  # convergence once: in seconds


def error_bar(stats: dict) -> tuple[float, float]:
    """(below, above) the mean of a summarize() entry's interval; (0, 0) without one (one seed)."""
    low, high = stats.get("ci_low", float("nan")), stats.get("ci_high", float("nan"))
    if not (math.isfinite(low) and math.isfinite(high)):
        return 0.0, 0.0
    return stats["mean"] - low, high - stats["mean"]


def interval_note(num_seeds: int, level: float) -> str:
    """What the bars of a plot (and the table's ±) are, for ``num_seeds`` episodes."""
    if num_seeds < 2:
        return "1 seed: no confidence interval"
    return (f"mean over {num_seeds} seeds with {int(round(level * 100))} % t confidence intervals "
            "(clipped at 0 for quantities that cannot be negative)")


def plot(summary: dict, bound: dict | None, path: Path, level: float, flight: dict | None = None,
         reward_key: str = "episode_reward", num_seeds: int = 2) -> None:
    names = list(summary)
    fig, axes = plt.subplots(2, 4, figsize=(16, 7.5))
    colours = plt.cm.tab10.colors
    for ax, label_key in zip(axes.flat, PLOTTED):
        metric = reward_key if label_key == "episode_reward" else label_key
        means = [summary[n][metric]["mean"] for n in names]
        below, above = zip(*(error_bar(summary[n][metric]) for n in names))
        ax.bar(range(len(names)), means, yerr=[below, above] if num_seeds > 1 else None, capsize=4,
               color=[colours[i % 10] for i in range(len(names))])
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right")
        ax.set_ylabel(METRIC_LABELS[label_key] + (f" ({reward_key[15:]})" if metric != label_key else ""))
        ax.set_xlabel("policy")
        if metric == "coverage_score" and bound is not None:
            ax.axhline(bound["coverage_score"], color="0.5", ls=":", lw=1, label=STATIC_LABEL)
        if metric == "coverage_score" and flight is not None:
            ax.axhline(flight["bound"], color="k", ls="--", lw=1, label=FLIGHT_LABEL)
        if metric == "coverage_score" and (bound is not None or flight is not None):
            ax.legend(loc="upper left", fontsize=7)
        if label_key in NON_NEGATIVE:
            ax.set_ylim(bottom=0.0)
        ax.grid(axis="y", alpha=0.3)
    for ax in axes.flat[len(PLOTTED):]:
        ax.axis("off")
    fig.suptitle(f"Evaluation: {interval_note(num_seeds, level)}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


register_configs()  # the _env_fields config: env.<field>=... without +


@hydra.main(config_path="../configs", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_or_exit(evaluate, cfg, list(HydraConfig.get().overrides.task), Path(HydraConfig.get().runtime.output_dir))


def evaluate(cfg: DictConfig, overrides: Sequence[str], out_dir: Path) -> None:
    config, seeds, configs, paths = checked_inputs(cfg, overrides)
    torch.set_num_threads(int(cfg.num_threads))
    log = out_dir / "solver.log"  # HiGHS's log (the MILP planner, the flight-aware bound's LP)
    reward_key = f"episode_reward_{config.reward}"  # which reward episode_reward sums, in every output
    policies = list(configs)
    built = {name: make_policy(name, UAVNavigationEnv(configs[name], num_envs=1, device=cfg.device, seed=seeds[0]), cfg, paths)
             for name in policies}  # fail early, before any episode
    flight_options = OmegaConf.to_container(cfg.flight_bound_options, resolve=True)

    results, timings = {}, {}
    bar = tqdm(total=len(policies) * len(seeds), desc="policies x seeds", unit="episode")
    for name, policy in built.items():
        bar.set_postfix_str(name)
        start = time.perf_counter()
        with solver_log(log):
            results[name] = evaluate_policy(policy, configs[name], seeds, cfg.device, level=cfg.level,
                                            on_episode=lambda seed, values: bar.update(1))
        timings[name] = time.perf_counter() - start
    bar.close()

    bound = None
    if cfg.upper_bound:
        start = time.perf_counter()
        bound = coverage_upper_bound(config, device=cfg.device, **OmegaConf.to_container(cfg.upper_bound_options))
        timings["upper_bound"] = time.perf_counter() - start
    flight = None
    if cfg.flight_bound:  # shipped for the presets, else cached per config (outputs/cache/flight_bound)
        start = time.perf_counter()
        with solver_log(log):
            flight = solve_flight_bound(config, **flight_options)
        timings["flight_bound"] = time.perf_counter() - start

    for r in results.values():
        r["per_seed"] = {reward_key if m == "episode_reward" else m: v for m, v in r["per_seed"].items()}
    metrics = [reward_key if m == "episode_reward" else m for m in METRICS]
    summary = {name: summarize(r["per_seed"], cfg.level) for name, r in results.items()}
    trained = {name: training_record(paths[name]) for name in policies if name in LEARNED}
    with open(out_dir / "evaluation.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["policy", "seed", *metrics])
        for name, r in results.items():
            for i, seed in enumerate(r["seeds"]):
                writer.writerow([name, seed, *(r["per_seed"][m][i] for m in metrics)])
    report = {
        "policies": summary,
        "per_seed": {name: r["per_seed"] for name, r in results.items()},
        "seeds": seeds,
        "confidence_level": cfg.level,
        "episode_reward": f"{reward_key}: the sum over slots of the team reward of env.reward={config.reward!r}",
        "checkpoints": trained,
        "upper_bound": None if bound is None else {
            "coverage_score": bound["coverage_score"],
            "link_free_coverage": bound["link_free_coverage"],
            "round_scores": bound["round_scores"],
            "positions_m": bound["positions_m"].tolist(),
        },
        "flight_bound": flight,
        "wall_time_s": timings,
        "config": OmegaConf.to_container(cfg, resolve=True),
        "env_config": config.to_dict(),
        "policy_env_configs": {name: c.to_dict() for name, c in configs.items() if c != config},
        "versions": versions(),
        "command": " ".join(sys.argv),
    }
    dump_json(report, out_dir / "evaluation.json")
    table = markdown_table(summary, bound, cfg.level, flight) + f"\n{interval_note(len(seeds), cfg.level)}.\n"
    (out_dir / "evaluation.md").write_text(table)
    plot(summary, bound, out_dir / "evaluation.png", cfg.level, flight, reward_key, len(seeds))
    print(table)
    for name, record in trained.items():
        print(training_line(name, record, summary[name][reward_key]["mean"], reward_key))
    print("wall time (s):", {k: round(v, 1) for k, v in timings.items()})
    if log.is_file() and log.stat().st_size:
        print(f"solver log (HiGHS): {log}")
    elif log.is_file():
        log.unlink()
    print(f"wrote {out_dir}/evaluation.{{csv,json,md,png}}")


if __name__ == "__main__":
    run_or_exit(main)

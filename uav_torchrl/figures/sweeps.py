"""Sampling-duration sweeps (Figs. 3a-c): the env at each decision interval over a fixed horizon."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from uav_torchrl.envs import UAVEnvConfig
from uav_torchrl.figures.outputs import band, evaluate, monotone_violations, roughness
from uav_torchrl.figures.style import band_note, plot_band


def at_sampling(config: UAVEnvConfig, dt_s: float, horizon_s: float, **fields: Any) -> UAVEnvConfig:
    """The env with decision interval ``dt_s`` over a fixed simulated horizon (``horizon_s / dt_s`` decisions).

    Our reading of the paper's "sampling duration": the time between two decisions. The speed is
    fixed, so a decision moves a UAV ``speed * dt_s`` metres; the horizon in seconds is the same for
    every dt so that convergence times in seconds compare like with like.
    """
    steps = max(1, int(round(horizon_s / dt_s)))
    return config.replace(decision_interval_s=float(dt_s), episode_steps=steps, **fields)


def sampling_sweep(make_policy, base: UAVEnvConfig, dts: Sequence[float], horizon_s: float,
                   reps: list[dict], log=print, label: str = "", **fields: Any) -> list[list[dict[str, float]]]:
    """[per dt][per replicate] metric means; ``make_policy(config, rep) -> (policy, eval_config)``."""
    out = []
    for dt in dts:
        config = at_sampling(base, dt, horizon_s, **fields)
        per_rep = []
        for rep in reps:
            policy, econf = make_policy(config, rep)
            per_rep.append(evaluate(policy, econf, rep["eval_seeds"]))
        out.append(per_rep)
        b = band((v["convergence_time_s"] for v in per_rep), floor=0.0)
        log(f"{label} dt={dt:.2f} s ({config.episode_steps} steps): convergence {b['mean']:.1f} s, "
            f"coverage {band(v['coverage_score'] for v in per_rep)['mean']:.3f}")
    return out


def sweep_rows(name: str, dts: Sequence[float], results: list[list[dict]], **extra: Any) -> tuple[list[dict], dict]:
    """CSV rows (one per dt) and the plotted stats of a sampling sweep."""
    rows, stats = [], {"convergence_time_s": [], "coverage_score": [], "convergence_steps": []}
    for dt, per_rep in zip(dts, results):
        row = {"method": name, **extra, "dt_s": float(dt)}
        for metric in stats:
            s = band((v[metric] for v in per_rep), floor=0.0)  # times, steps, scores: never negative
            stats[metric].append(s)
            prefix = {"convergence_time_s": "convergence", "coverage_score": "coverage",
                      "convergence_steps": "convergence_steps"}[metric]
            row.update({f"{prefix}_mean": s["mean"], f"{prefix}_ci_low": s["ci_low"], f"{prefix}_ci_high": s["ci_high"]})
        row["n"] = stats["convergence_time_s"][-1]["n"]
        row["per_seed_convergence_s"] = ";".join(f"{v['convergence_time_s']:.2f}" for v in per_rep)
        rows.append(row)
    return rows, stats


SWEEP_COLUMNS = ["method", "dt_s", "convergence_mean", "convergence_ci_low", "convergence_ci_high",
                 "convergence_steps_mean", "convergence_steps_ci_low", "convergence_steps_ci_high",
                 "coverage_mean", "coverage_ci_low", "coverage_ci_high", "n", "per_seed_convergence_s"]


def sweep_summary(dts: Sequence[float], stats: dict, horizon_s: float) -> dict[str, Any]:
    """Numbers behind the paper's convergence claims: trend, smoothness, settling at the largest dt."""
    conv = [s["mean"] for s in stats["convergence_time_s"]]
    return {
        "convergence_s": conv,
        "first_minus_last_s": conv[0] - conv[-1],
        "decreasing_violations": monotone_violations(conv, increasing=False, tol=0.0),
        "roughness_s": roughness(conv),
        "half_width_at_last_dt_s": (stats["convergence_time_s"][-1]["ci_high"] - stats["convergence_time_s"][-1]["ci_low"]) / 2,
        "settled_fraction_of_horizon_at_last_dt": conv[-1] / horizon_s,
        "coverage": [s["mean"] for s in stats["coverage_score"]],
    }


def plot_sweep(axes, dts: Sequence[float], stats: dict, style: Mapping[str, Any]) -> None:
    plot_band(axes[0], list(dts), stats["convergence_time_s"], style)
    plot_band(axes[1], list(dts), stats["coverage_score"], style)


def label_sweep_axes(axes, horizon_s: float, title: str, n: int) -> None:
    axes[0].axhline(horizon_s, color="0.5", ls=":", lw=1)
    axes[0].text(0.99, horizon_s, "horizon (= not settled)", ha="right", va="bottom", fontsize=7, color="0.3",
                 transform=axes[0].get_yaxis_transform())
    axes[0].set_xlabel("sampling duration (decision interval, s)")
    axes[0].set_ylabel("convergence time (s)")
    axes[0].set_ylim(bottom=0, top=horizon_s * 1.08)  # convergence times lie in [0, horizon]
    axes[0].set_title(f"{title}\n{band_note(n)}")
    axes[0].legend(loc="lower right")
    axes[1].set_xlabel("sampling duration (decision interval, s)")
    axes[1].set_ylabel("coverage score (mean $F_m/T$)")
    axes[1].set_ylim(0, min(1.0, axes[1].get_ylim()[1]))  # a t band from few seeds can overshoot [0, 1]
    axes[1].set_title("coverage score of the same episodes")

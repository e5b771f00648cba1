"""Figure style: one colour, marker and line style per method (Okabe-Ito), mean lines with 95 % t bands."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any


# Okabe-Ito colours, plus a marker and a line style each, so the lines stay apart in greyscale.
PALETTE = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#7F7F7F", "#882255",
           "#332288", "#117733"]
MARKERS = ["o", "s", "^", "D", "v", "P", "X", "*", "h", "<", "p"]
LINESTYLES = ["-", "--", "-.", ":", (0, (5, 1)), (0, (3, 1, 1, 1)), (0, (1, 1)), "-", "-", "-", "-"]
SERIES = {
    "dqn": ("DQN (paper network)", 0), "drl_ec3": ("DRL-EC3 / DRL-JSAC (DDPG)", 1), "frontier": ("frontier (TF-UAV stand-in)", 2),
    "evolutionary": ("evolutionary (breeder GA)", 3), "lloyd": ("Lloyd / Voronoi", 4), "greedy": ("greedy SINR ascent", 5),
    "random": ("random", 7), "upper_bound": ("static greedy placement (ignores flight)", 6),
    "flight_bound": ("flight-aware upper bound (LP)", 6), "milp": ("MILP planner", 8),
    "navigator": ("navigator (per-UAV DQN, ours)", 9), "team": ("team navigator (MAPPO, ours)", 10),
}


def series_style(name: str, index: int | None = None) -> dict[str, Any]:
    label, i = SERIES.get(name, (name, index if index is not None else 0))
    if index is not None and name not in SERIES:
        i = index
    return {"label": label, "color": PALETTE[i % len(PALETTE)], "marker": MARKERS[i % len(MARKERS)],
            "linestyle": LINESTYLES[i % len(LINESTYLES)]}


def apply_style() -> Any:
    """matplotlib (Agg) with print-readable defaults; returns pyplot."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({
        "font.size": 10, "axes.labelsize": 10, "axes.titlesize": 10, "legend.fontsize": 8,
        "xtick.labelsize": 9, "ytick.labelsize": 9, "lines.linewidth": 1.8, "lines.markersize": 5,
        "axes.grid": True, "grid.alpha": 0.3, "savefig.dpi": 110, "figure.dpi": 110,
        "axes.spines.top": False, "axes.spines.right": False,
    })
    return plt


def plot_band(ax, x: Sequence[float], stats: Sequence[Mapping[str, float]], style: Mapping[str, Any],
              band_alpha: float = 0.18, markevery: int | None = None) -> None:
    """Mean line with a shaded 95 % band (ci_low, ci_high) in the same colour."""
    mean = [s["mean"] for s in stats]
    ax.plot(x, mean, label=style["label"], color=style["color"], marker=style.get("marker"),
            linestyle=style.get("linestyle", "-"), markevery=markevery)
    low, high = [s["ci_low"] for s in stats], [s["ci_high"] for s in stats]
    if any(lo != hi for lo, hi in zip(low, high)):
        ax.fill_between(x, low, high, color=style["color"], alpha=band_alpha, linewidth=0)


def band_note(n: int) -> str:
    return f"mean over {n} seeds, shaded: 95 % t interval (clipped at 0 where negative is impossible)" if n > 1 else "1 seed (no interval)"

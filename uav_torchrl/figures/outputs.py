"""Figure recipes' numbers and files: per-replicate means and bands, curve checks, and
``write_outputs`` (<name>.png, .csv, .json)."""

from __future__ import annotations

import csv
import hashlib
import math
import os
import platform
import re
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from uav_torchrl.envs import UAVEnvConfig
from uav_torchrl.evaluation import evaluate_policy, mean_ci
from uav_torchrl.jsonio import dump_json


def evaluate(policy, config: UAVEnvConfig, seeds: Sequence[int]) -> dict[str, float]:
    """Mean over ``seeds`` (one greedy episode each, the evaluation harness) of every metric."""
    result = evaluate_policy(policy, config, list(seeds))
    return dict(result["mean"])


def band(values: Iterable[float], floor: float | None = None) -> dict[str, float]:
    """Mean and 95 % t interval over replicates; with one replicate the band collapses to the mean.
    ``floor``: the least value the quantity can take (0 for a coverage score, a distance, a
    convergence time): ci_low is raised to it when the t interval reaches below."""
    v = [float(x) for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    if not v:
        return {"mean": float("nan"), "ci_low": float("nan"), "ci_high": float("nan"), "n": 0}
    s = mean_ci(v)
    low, high = (s["mean"], s["mean"]) if s["n"] < 2 else (s["ci_low"], s["ci_high"])
    if floor is not None:
        low = max(low, floor)
    return {"mean": s["mean"], "ci_low": low, "ci_high": high, "n": s["n"]}


def roughness(y: Sequence[float]) -> float:
    """Mean absolute second difference of a curve: 0 for a straight line, large for a zig-zag."""
    y = [float(v) for v in y]
    if len(y) < 3:
        return 0.0
    return sum(abs(y[i + 1] - 2 * y[i] + y[i - 1]) for i in range(1, len(y) - 1)) / (len(y) - 2)


def monotone_violations(y: Sequence[float], increasing: bool = True, tol: float = 0.0) -> int:
    """Number of adjacent pairs that go the wrong way by more than ``tol``."""
    sign = 1.0 if increasing else -1.0
    return sum(1 for a, b in zip(y, y[1:]) if sign * (b - a) < -tol)


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("uav_torchrl", "torch", "torchrl", "tensordict", "hydra-core", "omegaconf", "matplotlib", "numpy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> None:
    if columns is None:
        columns = []
        for row in rows:
            columns += [k for k in row if k not in columns]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in columns})


REPO_ROOT = Path(__file__).resolve().parents[2]
"""The repository: the paths a figure's JSON records are relative to it."""

_PATH_IN_TEXT = re.compile(r"(?<![\w.:/~-])/[^\s,;\[\]{}()'\"]+")  # an absolute path inside a command line


def repo_relative(path: str | Path, root: str | Path = REPO_ROOT) -> str:
    """An absolute ``path`` relative to ``root`` (``../runs/x`` when it lies outside); a relative one as it is."""
    text = str(path)
    return os.path.relpath(text, root) if os.path.isabs(text) else text


def relative_paths(report: Any, root: str | Path = REPO_ROOT, text_keys: Sequence[str] = ("command",)) -> Any:
    """``report`` (JSON-like) with every string that is an absolute path made ``repo_relative``, and
    the absolute paths inside the ``text_keys`` strings (a command line) too."""
    if isinstance(report, Mapping):
        return {k: (_PATH_IN_TEXT.sub(lambda m: repo_relative(m.group(0), root), v) if k in text_keys and isinstance(v, str)
                    else relative_paths(v, root, text_keys)) for k, v in report.items()}
    if isinstance(report, (list, tuple)):
        return [relative_paths(v, root, text_keys) for v in report]
    if isinstance(report, str) and os.path.isabs(report) and not any(c.isspace() for c in report):
        return repo_relative(report, root)
    return report


def sha256_of(path: str | Path) -> str | None:
    """The file's sha256 (hex), or None when there is no such file."""
    if not os.path.isfile(path):
        return None
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def checkpoint_hashes(record: Mapping[str, Any]) -> dict[str, str | None]:
    """{repo-relative path: sha256} of every checkpoint (a ``.pt`` path) that a figure's JSON names under
    its ``*checkpoints`` and ``*runs`` keys, at any depth (lists, {learning rate: [paths]}, run records)."""
    found: list[str] = []

    def walk(value: Any) -> None:
        if isinstance(value, (str, Path)) and str(value).endswith(".pt"):
            found.append(str(value))
        elif isinstance(value, Mapping):
            for v in value.values():
                walk(v)
        elif isinstance(value, (list, tuple)):
            for v in value:
                walk(v)

    for key, value in record.items():
        if key.endswith("checkpoints") or key.endswith("runs"):
            walk(value)
    return {repo_relative(p): sha256_of(p) for p in dict.fromkeys(found)}


def write_outputs(run_dir: str | Path, name: str, fig, rows: Sequence[Mapping[str, Any]], cfg: DictConfig,
                  reps: list[dict], start_time: float, columns: Sequence[str] | None = None,
                  **extra: Any) -> dict[str, str]:
    """Write <name>.png, <name>.csv and <name>.json into run_dir; returns their paths. The JSON's paths
    (the command line's included) are relative to the repository, and ``checkpoint_sha256`` holds the
    sha256 of each checkpoint it names (``checkpoint_hashes``)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    png, csv_path, js = run_dir / f"{name}.png", run_dir / f"{name}.csv", run_dir / f"{name}.json"
    fig.savefig(png, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    write_csv(csv_path, rows, columns)
    report = {
        "recipe": name,
        "quick": bool(cfg.get("quick", False)),
        "config": OmegaConf.to_container(cfg, resolve=True),
        "seeds": reps,
        "versions": versions(),
        "wall_time_s": time.perf_counter() - start_time,
        "num_threads": torch.get_num_threads(),
        "command": " ".join(sys.argv),
        **extra,
        "checkpoint_sha256": checkpoint_hashes(extra),
    }
    report = relative_paths(_plain(report))
    dump_json(report, js, default=_json_default)
    return {"png": str(png), "csv": str(csv_path), "json": str(js)}


def finish(run_dir: str | Path, name: str, fig, rows: Sequence[Mapping[str, Any]], cfg: DictConfig, reps: list[dict],
           start_time: float, columns: Sequence[str] | None = None, **extra: Any) -> dict[str, str]:
    """``write_outputs`` and the line that says what was written and how long the figure took."""
    paths = write_outputs(run_dir, name, fig, rows, cfg, reps, start_time, columns, **extra)
    print(f"wrote {paths['png']} (+ .csv, .json) in {time.perf_counter() - start_time:.0f} s")
    return paths


def _plain(obj: Any) -> Any:
    """``obj`` with tensors, configs and paths turned into JSON values (``_json_default``), so that
    ``relative_paths`` sees every string."""
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    return _plain(_json_default(obj))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.tolist()
    if isinstance(obj, UAVEnvConfig):
        return obj.to_dict()
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)

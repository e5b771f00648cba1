"""The pieces of the one training loop (training/runner.py), with plain arguments (TorchRL sota-script style).

    set-up:      validate_common, start_run (resume checkpoint, threads, seed, run folder), make_run_logger
    signals:     StopSignals (SIGINT / SIGTERM -> checkpoint and stop), stopped_in_training, SIGNAL_EXIT_CODES
    validation:  greedy_evaluation, validate_and_select (periodic greedy evaluation + keep-best), select_best
    checkpoint:  RunCounters (frames, updates, history, best), run_record, write_checkpoint
    final:       finish_run (final greedy evaluation, metrics.json, learning_curve.png, closes the logger)
"""

from __future__ import annotations

import importlib.metadata as md
import logging
import os
import platform
import signal
import time
import uuid
from contextlib import ExitStack
from dataclasses import dataclass, field
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf, open_dict
from torchrl._utils import timeit
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from uav_torchrl.jsonio import dump_json
from uav_torchrl.algorithms.base import positive_int
from uav_torchrl.cli import checked_env_config
from uav_torchrl.evaluation import evaluate_policy
from uav_torchrl.checkpoint import FORMAT, load_checkpoint, save_checkpoint
from uav_torchrl.training.sweeps import sweep_name

CHECKPOINT_FILE, BEST_FILE, VERSIONS_FILE, WANDB_ID_FILE = "checkpoint.pt", "best_policy.pt", "versions.json", "wandb_id.txt"


# ------------------------------------------------------------------ set-up
def validate_common(cfg: DictConfig) -> None:
    """The checks every loop shares (env, collector, eval, checkpoint, logger, device): a bad
    value raises a one-line ValueError naming the key, before anything is written."""
    checked_env_config(OmegaConf.to_container(cfg.env, resolve=True))  # every field, and the floor plan loads
    c = cfg.collector
    num_envs = positive_int("collector.num_envs", c.num_envs)
    fpb = positive_int("collector.frames_per_batch", c.frames_per_batch)
    positive_int("collector.total_frames", c.total_frames)
    if fpb % num_envs:
        raise ValueError(f"collector.frames_per_batch={fpb}: must be a multiple of collector.num_envs={num_envs}")
    if c.total_frames < fpb:
        raise ValueError(f"collector.total_frames={c.total_frames}: less than one batch (collector.frames_per_batch="
                         f"{fpb}); a run trains whole batches")
    if "learning_starts" in c:
        check_learning_starts(c.total_frames, c.learning_starts)
    for key in ("eval.every_frames", "eval.num_seeds", "eval.final_episodes", "checkpoint.every_frames", "num_threads"):
        positive_int(key, OmegaConf.select(cfg, key))
    if not isinstance(cfg.seed, int) or isinstance(cfg.seed, bool) or cfg.seed < 0:
        raise ValueError(f"seed={cfg.seed!r}: must be an integer >= 0")
    if not isinstance(cfg.eval.get("keep_best", False), bool):
        raise ValueError(f"eval.keep_best={cfg.eval.keep_best!r}: must be true or false")
    if cfg.logger.backend not in ("wandb", "csv", "none"):
        raise ValueError(f"unknown logger {cfg.logger.backend!r}; available: ['wandb', 'csv', 'none']")
    if cfg.device not in ("cpu", "cuda") and not str(cfg.device).startswith("cuda:"):
        raise ValueError(f"device={cfg.device!r}: allowed values are cpu, cuda, cuda:N")
    if str(cfg.device).startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device={cfg.device!r}: CUDA is not available on this machine")


def check_learning_starts(total_frames: int, learning_starts: int) -> None:
    """A run whose budget ends before learning starts would make no gradient update: refused."""
    if total_frames <= learning_starts:
        raise ValueError(f"collector.total_frames={total_frames} <= collector.learning_starts={learning_starts}: "
                         "the run would make no gradient update; raise total_frames or lower learning_starts")


def start_run(cfg: DictConfig, run_dir: str) -> dict | None:
    """Loads and checks cfg.resume's checkpoint (None for a fresh run), names a sweep's W&B group,
    sets torch's threads and seed, writes run_dir/config.yaml (resolved) and versions.json."""
    resume = load_checkpoint(cfg.resume) if cfg.get("resume") else None
    if resume is not None:
        check_resume_config(cfg, resume["cfg"], cfg.resume)
        if cfg.collector.total_frames < resume["frames"]:
            raise ValueError(f"collector.total_frames={cfg.collector.total_frames}: the checkpoint {cfg.resume!r} "
                             f"is already at {resume['frames']} frames")
    if cfg.logger.get("group") is None and (group := sweep_name()) is not None:
        with open_dict(cfg):  # every run of a Hydra sweep in one W&B group: the sweep's name
            cfg.logger.group = group
    torch.set_num_threads(int(cfg.num_threads))  # the env and the networks share these threads
    torch.manual_seed(cfg.seed)
    os.makedirs(run_dir, exist_ok=True)
    OmegaConf.save(cfg, os.path.join(run_dir, "config.yaml"), resolve=True)
    dump_json(package_versions(), os.path.join(run_dir, VERSIONS_FILE))
    return resume


def package_versions() -> dict[str, str]:
    """{"python": "3.x.y", "torch": ..., ...}: the versions a run was made with."""
    out = {"python": platform.python_version()}
    for name in ("torch", "torchrl", "tensordict", "uav_torchrl", "hydra-core", "wandb"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            pass
    return out


def make_run_logger(cfg: DictConfig, run_dir: str):
    """cfg.logger's TorchRL logger (None for "none"). W&B: the run's id is kept in run_dir/wandb_id.txt,
    so a resumed run continues the same W&B run (``resume="allow"``)."""
    run_id = None
    if cfg.logger.backend == "wandb":
        path = os.path.join(run_dir, WANDB_ID_FILE)
        if os.path.isfile(path):
            run_id = open(path).read().strip()
        else:
            run_id = uuid.uuid4().hex[:8]  # W&B run ids: lowercase letters and digits
            with open(path, "w") as fh:
                fh.write(run_id + "\n")
    return make_logger(
        cfg.logger.backend, run_dir, cfg.logger.exp_name, mode=cfg.logger.get("mode", "offline"),
        project=cfg.logger.get("project"), group=cfg.logger.get("group"),
        config=OmegaConf.to_container(cfg, resolve=True), id=run_id,
    )


def log_metrics(logger, metrics: dict[str, float], frames: int) -> None:
    """Every metric, and torchrl's timers (time/...), at step ``frames``."""
    if logger is not None:
        for k, v in {**metrics, **timeit.todict(prefix="time")}.items():
            logger.log_scalar(k, v, step=frames)


def progress_bar(total: int, initial: int, progress: bool) -> tuple[tqdm, ExitStack]:
    """The frames bar, and a stack (close it with the bar) routing TorchRL's INFO lines through
    ``tqdm.write`` while the bar is shown, so they do not break it."""
    bar = tqdm(total=total, initial=initial, unit="frame", dynamic_ncols=True, disable=not progress)
    stack = ExitStack()
    if not bar.disable:
        stack.enter_context(logging_redirect_tqdm(loggers=[logging.getLogger("torchrl")]))
    return bar, stack


def make_logger(backend: str, run_dir: str, exp_name: str, **kwargs: Any):
    """TorchRL logger: "wandb" (offline unless mode=online), "csv" or "none" (returns None)."""
    if backend == "none":
        return None
    if backend == "csv":
        from torchrl.record.loggers.csv import CSVLogger

        return CSVLogger(exp_name=exp_name, log_dir=run_dir)
    if backend == "wandb":
        from torchrl.record.loggers.wandb import WandbLogger

        os.environ.setdefault("WANDB_SILENT", "true")
        mode = kwargs.get("mode", "offline")
        return WandbLogger(
            exp_name=exp_name,
            offline=mode != "online",
            save_dir=run_dir,
            project=kwargs.get("project", "uav-torchrl"),
            group=kwargs.get("group"),
            config=kwargs.get("config"),
            id=kwargs.get("id"),  # a resumed run's id: the same W&B run continues (resume="allow")
        )
    raise ValueError(f"unknown logger {backend!r}; available: ['wandb', 'csv', 'none']")


# ------------------------------------------------------------------ resume config
# Settings a resumed run may change (prefixes of dotted keys); every other setting is the saved run's.
RESUME_MAY_CHANGE = ("logger", "eval", "checkpoint", "collector.total_frames", "collector.max_train_time_s",
                     "num_threads", "resume")


def dotted(tree: Any, prefix: str = "") -> dict[str, Any]:
    """{"a.b": leaf} of a nested dict (lists are leaves)."""
    if not isinstance(tree, dict):
        return {prefix: tree}
    out: dict[str, Any] = {}
    for k, v in tree.items():
        out.update(dotted(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def override_keys(overrides: list[str]) -> list[str]:
    """The keys of Hydra override strings ("+a.b=1" -> "a.b"), Hydra's own left out."""
    keys = (o.lstrip("~+").split("=", 1)[0] for o in overrides)
    return [k for k in keys if not (k == "hydra" or k.startswith("hydra."))]


def _may_change(key: str) -> bool:
    return any(key == p or key.startswith(p + ".") for p in RESUME_MAY_CHANGE)


def check_resume_config(cfg: DictConfig, saved: dict, path: str) -> None:
    """One-line ValueError listing every setting that differs from the checkpoint's run config
    (except those in RESUME_MAY_CHANGE; a setting the checkpoint's code did not have yet is not compared)."""
    now, before = dotted(OmegaConf.to_container(cfg, resolve=True)), dotted(saved)
    keys = sorted(k for k in before if not _may_change(k) and now.get(k) != before[k])
    if keys:
        detail = "; ".join(f"{k}: checkpoint {before.get(k)!r} vs now {now.get(k)!r}" for k in keys)
        raise ValueError(f"cannot resume from {path!r}: incompatible config ({detail}); "
                         f"only {', '.join(RESUME_MAY_CHANGE[:-1])} may change")


def resume_config(cfg: DictConfig, overrides: list[str]) -> DictConfig:
    """The run config for ``resume=PATH``: the checkpoint's saved config, with the command-line
    ``overrides`` (Hydra's override strings, e.g. ``logger=csv``) of the settings that may change
    taken from ``cfg`` (the config Hydra composed). An override of any other setting must leave it
    as saved, else a one-line ValueError lists every differing key."""
    path = str(cfg.resume)
    saved = OmegaConf.create(load_checkpoint(path)["cfg"])
    with open_dict(cfg):  # settings newer than the checkpoint keep their composed (default) values
        saved = OmegaConf.merge(cfg, saved)
    with open_dict(saved):
        saved.resume = path
        for key in override_keys(overrides):
            if _may_change(key):
                OmegaConf.update(saved, key, OmegaConf.select(cfg, key), merge=False, force_add=True)
    fixed = [k for k in set(override_keys(overrides)) if not _may_change(k)]
    now = dotted(OmegaConf.to_container(cfg, resolve=True))
    before = dotted(OmegaConf.to_container(saved, resolve=True))
    keys = sorted(k for k in set(now) | set(before)
                  if any(k == f or k.startswith(f + ".") for f in fixed) and now.get(k) != before.get(k))
    if keys:
        detail = "; ".join(f"{k}: checkpoint {before.get(k)!r} vs now {now.get(k)!r}" for k in keys)
        raise ValueError(f"cannot resume from {path!r}: the run's settings cannot change ({detail}); "
                         f"only {', '.join(RESUME_MAY_CHANGE[:-1])} may")
    return saved


# ------------------------------------------------------------------ signals
SIGNAL_EXIT_CODES = {"SIGINT": 130, "SIGTERM": 143}  # 128 + the signal's number: what a scheduler reads


class RunInterrupted(Exception):
    """A SIGINT / SIGTERM during the final evaluation (the checkpoint already holds the whole run)."""


class StopSignals:
    """SIGINT and SIGTERM handlers for a training run (installed in the main thread; elsewhere a no-op).

    While training, a signal sets ``requested`` (and ``name``): the loop finishes its batch,
    checkpoints and stops. Inside ``finish_run`` (the final evaluation) a signal raises
    ``RunInterrupted`` at once. ``restore()`` puts the previous handlers back.
    """

    def __init__(self) -> None:
        self.requested, self.name, self._raise = False, None, False
        self._previous: dict = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self._previous[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread
                pass

    def _handle(self, signum, _frame) -> None:
        self.requested, self.name = True, signal.Signals(signum).name
        if self._raise:
            self._raise = False
            raise RunInterrupted(self.name)

    def raise_on_signal(self, on: bool) -> None:
        if on and self.requested:
            raise RunInterrupted(self.name)
        self._raise = on

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}


def stopped(stop: StopSignals, frames: int, **extra: Any) -> dict:
    """The return value of an interrupted run: {"interrupted": True, "frames": ..., "signal": name}
    ("signal" only when a real signal stopped it: the recipes exit with SIGNAL_EXIT_CODES[name])."""
    return {"interrupted": True, "frames": frames, **extra, **({"signal": stop.name} if stop.name else {})}


def stopped_in_training(stop: StopSignals, run_dir: str, frames: int, total_frames: int, logger=None) -> dict:
    """The one-line message and the return value of a run stopped between batches (checkpoint written);
    closes a W&B logger (the resumed run continues it)."""
    tqdm.write(f"{stop.name or 'stopped'} at {frames} of {total_frames} frames: checkpoint written to "
               f"{run_dir}/{CHECKPOINT_FILE} (continue with resume={run_dir})")
    stop.restore()
    close_logger(logger)
    return stopped(stop, frames)


def close_logger(logger) -> None:
    """Finishes a W&B run (its files flushed); other loggers need nothing."""
    if logger is not None and type(logger).__name__ == "WandbLogger":
        logger.experiment.finish()


# ------------------------------------------------------------------ validation and selection
def greedy_evaluation(actor, config, seeds, device) -> dict:
    """evaluate_policy on held-out seeds, without touching the training RNG streams."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # single-scenario episodes: tensors too small to gain from threads
    try:
        with torch.random.fork_rng(devices=[]), torch.no_grad():
            return evaluate_policy(actor, config, list(seeds), device=device)
    finally:
        torch.set_num_threads(threads)


def periodic_evaluation(actor, env_config, eval_seeds, device, frames, metrics, history) -> None:
    """Greedy evaluation during training: adds eval/<metric> to ``metrics`` and a row to history["eval"]."""
    with timeit("eval"):
        result = greedy_evaluation(actor, env_config, eval_seeds, device)
    for k, v in result["mean"].items():
        metrics[f"eval/{k}"] = v
    history["eval"].append({"frames": frames, **result["mean"]})


def validate_and_select(actor, env_config, seeds, device, frames: int, metrics: dict, counters: "RunCounters",
                        weights: torch.nn.Module | None) -> None:
    """A periodic greedy evaluation of ``actor`` on the validation ``seeds`` (eval/... in ``metrics``,
    a row in counters.history["eval"]); with ``weights`` (the module to keep: keep-best) the best
    evaluation's weights so far in counters.best."""
    periodic_evaluation(actor, env_config, seeds, device, frames, metrics, counters.history)
    if weights is not None:
        counters.best = track_best(counters.best, frames, metrics["eval/coverage_score"], weights.state_dict())


def track_best(best: dict | None, frames: int, score: float, weights: dict) -> dict:
    """The weights of the best periodic greedy evaluation so far (a tie keeps the earlier; best=None: these)."""
    if best is not None and score <= best["coverage_score"]:
        return best
    return {"frames": int(frames), "coverage_score": float(score),
            "weights": {k: v.detach().clone() for k, v in weights.items()}}


def select_best(best: dict, module: torch.nn.Module, record: dict, weights_key: str, run_dir: str) -> dict:
    """Loads the kept weights into ``module`` (for the final evaluation) and writes them with ``record``
    (the checkpoint's config fields) to run_dir/best_policy.pt, which ``load_policy`` reads like a
    checkpoint; returns metrics.json's "selected" entry. checkpoint.pt keeps the last state (resume)."""
    module.load_state_dict(best["weights"])
    save_checkpoint({**record, weights_key: best["weights"], "frames": best["frames"]}, os.path.join(run_dir, BEST_FILE))
    return {"file": BEST_FILE, "frames": best["frames"], "validation_coverage_score": best["coverage_score"]}


# ------------------------------------------------------------------ checkpoint
@dataclass
class RunCounters:
    """What every loop counts and checkpoints: frames, updates, batches, training seconds before this
    call, the learning curves (history) and the kept best weights (keep-best)."""

    frames: int = 0
    updates: int = 0
    batches: int = 0
    elapsed_s: float = 0.0
    history: dict = field(default_factory=lambda: {"train": [], "eval": []})
    best: dict | None = None
    started: float = field(default_factory=time.perf_counter)  # this call's start (not saved)
    frames_at_start: int = 0

    @classmethod
    def resumed(cls, ckpt: dict | None) -> "RunCounters":
        """The counters of a checkpoint (a fresh run's for None)."""
        if ckpt is None:
            return cls()
        return cls(ckpt["frames"], ckpt["updates"], ckpt["batches"], ckpt["elapsed_s"], ckpt["history"],
                   ckpt.get("best"), frames_at_start=ckpt["frames"])

    def train_time_s(self) -> float:
        return self.elapsed_s + (time.perf_counter() - self.started)

    def frames_per_s(self) -> float:
        """Frames per second of this call (a resumed run counts from its checkpoint)."""
        return (self.frames - self.frames_at_start) / max(time.perf_counter() - self.started, 1e-9)

    def saved(self) -> dict[str, Any]:
        return {"frames": self.frames, "updates": self.updates, "batches": self.batches,
                "elapsed_s": self.train_time_s(), "history": self.history, "best": self.best}


def run_record(cfg: DictConfig, env_config, model_cfg: dict, **extra: Any) -> dict[str, Any]:
    """What a checkpoint (and best_policy.pt) says about its run: format, env config, run config, model config."""
    return {"format": FORMAT, **extra, "env_config": env_config.to_dict(),
            "cfg": OmegaConf.to_container(cfg, resolve=True), "model_cfg": model_cfg}


def write_checkpoint(run_dir: str, record: dict, counters: RunCounters, state: dict[str, Any],
                     rng: dict[str, torch.Tensor] | None = None) -> None:
    """run_dir/checkpoint.pt (atomically): ``record``, the counters, the loop's ``state`` (modules'
    state dicts, ...) and "rng": torch's global RNG state plus the loop's own ``rng`` states."""
    with timeit("checkpoint"):
        save_checkpoint({**record, **counters.saved(), **state, "rng": {"torch": torch.get_rng_state(), **(rng or {})}},
                        os.path.join(run_dir, CHECKPOINT_FILE))


def next_multiple(frames: int, every: int) -> int:
    """The first multiple of ``every`` after ``frames`` (when the next evaluation / checkpoint is due)."""
    return (frames // every + 1) * every


# ------------------------------------------------------------------ final evaluation
def finish_run(actor, env_config, cfg, device, run_dir, logger, history, run_info, title, logged,
               signals: StopSignals) -> dict:
    """Final greedy evaluation on cfg.eval's held-out seeds; writes metrics.json (atomically) and
    learning_curve.png, logs ``logged`` metrics and closes W&B. A SIGINT / SIGTERM during the
    evaluation stops it (one line, nothing written, {"interrupted": True, "stage": "final_evaluation",
    "signal": name}); ``signals``' old handlers are restored either way."""
    try:
        return _final_evaluation(actor, env_config, cfg, device, run_dir, logger, history, run_info, title, logged,
                                 signals)
    except RunInterrupted:
        frames = run_info["frames"]
        tqdm.write(f"{signals.name} during the final evaluation: {run_dir}/{CHECKPOINT_FILE} holds all {frames} "
                   f"frames; no metrics.json written (evaluate with resume={run_dir})")
        close_logger(logger)
        return stopped(signals, frames, stage="final_evaluation")
    finally:
        signals.restore()


def _final_evaluation(actor, env_config, cfg, device, run_dir, logger, history, run_info, title, logged,
                      signals: StopSignals) -> dict:
    final_seeds = [cfg.eval.final_seed_offset + i for i in range(cfg.eval.final_episodes)]
    signals.raise_on_signal(True)
    try:
        result = greedy_evaluation(actor, env_config, final_seeds, device)
    finally:
        signals.raise_on_signal(False)
    out = {
        **result["mean"],
        "summary": result["summary"],
        "eval_seeds": final_seeds,
        **run_info,
        "frames_per_s": run_info["frames"] / max(run_info["train_time_s"], 1e-9),
        "observation": env_config.observation,
        "reward": env_config.reward,
        "seed": cfg.seed,
        "versions": package_versions(),
        "timers": timeit.todict(percall=False),
    }
    dump_json(out, os.path.join(run_dir, "metrics.json"), default=float)
    plot_learning_curve(history, os.path.join(run_dir, "learning_curve.png"), title)
    if logger is not None:
        for k in logged:
            logger.log_scalar(f"final/{k}", result["mean"][k], step=run_info["frames"])
    close_logger(logger)
    return out


def plot_learning_curve(history: dict, path: str, title: str) -> None:
    """Training episodes' and greedy validation coverage against frames, to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    if history["train"]:
        ax.plot([h["frames"] for h in history["train"]], [h["coverage_score"] for h in history["train"]],
                label="training episodes (exploring)", alpha=0.7)
    if history["eval"]:
        ax.plot([h["frames"] for h in history["eval"]], [h["coverage_score"] for h in history["eval"]],
                "o-", label="greedy, held-out seeds")
    ax.set_xlabel("frames (scenario-steps)")
    ax.set_ylabel("coverage score (mean F_m / T)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

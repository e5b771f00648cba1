"""``train(cfg, run_dir)``: the one training loop, over the learner that ``loss.name`` names.

Every learner (uav_torchrl/algorithms/: the DQN family, MAPPO, goal-DQN, DDPG for DRL-EC3, ...) is one
module with a ``Learner`` class (algorithms/base.py); this loop drives all of them the same way:

    set-up        the config checks (the common ones, the learner's, keys it does not read),
                  start_run (resume checkpoint, threads, seed, run folder), the learner's parts,
                  restore (resume=) or begin (a fresh run: e.g. MAPPO's warm start)
    validate      greedy, on the validation seeds, at frame 0 and every eval.every_frames;
                  eval.keep_best keeps the best weights (best_policy.pt)
    each batch    learner.collect -> learner.learn -> log (W&B / CSV, torchrl timers) -> checkpoint
                  every checkpoint.every_frames
    stop          SIGINT / SIGTERM (also before the first batch): checkpoint and exit 130 / 143,
                  resume=RUN continues exactly; collector.max_train_time_s: checkpoint, then the
                  final evaluation as at the end
    final         the final greedy evaluation on the test seeds (metrics.json, learning_curve.png)
"""

from __future__ import annotations

import logging
import os
import time

import torch
from omegaconf import DictConfig
from torchrl._utils import timeit
from tqdm import tqdm

from uav_torchrl.algorithms import learner_class
from uav_torchrl.training.config_keys import check_config_keys
from uav_torchrl.training.phases import (
    RunCounters, StopSignals, finish_run, log_metrics, make_run_logger, next_multiple, progress_bar, run_record,
    select_best, start_run, stopped_in_training, validate_and_select, validate_common, write_checkpoint,
)

__all__ = ["train", "validate_config"]

POSTFIX = {"train/coverage": "cov", "train/epsilon": "eps", "train/entropy": "entropy", "train/sigma": "sigma",
           "eval/coverage_score": "eval_cov"}


def log_libraries_to(run_dir: str):
    """TorchRL's INFO lines go to run_dir/run.log instead of the screen; returns the undo."""
    torchrl_log = logging.getLogger("torchrl")
    saved = torchrl_log.handlers[:], torchrl_log.propagate
    handler = logging.FileHandler(os.path.join(run_dir, "run.log"))
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    torchrl_log.handlers, torchrl_log.propagate = [handler], False

    def undo() -> None:
        handler.close()
        torchrl_log.handlers, torchrl_log.propagate = saved

    return undo


def validate_config(cfg: DictConfig, command_line: list[str] | None = None):
    """The learner class of cfg after every check (common, the learner's own, the keys given on the
    ``command_line`` that it does not read): one-line ValueErrors."""
    cls = learner_class(cfg.loss.name)
    validate_common(cfg)
    cls.validate(cfg)
    check_config_keys(cfg, cls, command_line or [])
    return cls


def train(cfg: DictConfig, run_dir: str, *, stop_after_batches: int | None = None, progress: bool = True,
          command_line: list[str] | None = None) -> dict:
    """Train, evaluate and write config.yaml, versions.json, checkpoint.pt, metrics.json, learning_curve.png.

    stop_after_batches: stop as if interrupted after that many batches of this call (the resume
    tests). command_line: the overrides the user gave (the recipe's), checked against what the
    learner reads. Returns the metrics dict ({"interrupted": True, "frames": ..., "signal": ...} if stopped).
    """
    cls = validate_config(cfg, command_line)
    stop = StopSignals()  # from here on a SIGINT / SIGTERM ends in a checkpoint, even before the first batch
    learner, bar, quiet_bar, library_log = None, None, None, None
    try:
        resume = start_run(cfg, run_dir)
        library_log = log_libraries_to(run_dir)
        learner = cls(cfg, run_dir)
        counters = RunCounters.resumed(resume)
        if resume is not None:
            learner.restore(resume)
            torch.set_rng_state(resume["rng"]["torch"])
            run_info = dict(resume.get("run_info") or {})
        else:
            run_info = learner.begin(progress)
        logger = make_run_logger(cfg, run_dir)
        record = run_record(cfg, learner.env_config, learner.model_record, **learner.record_extra)
        eval_seeds = [cfg.eval.seed_offset + i for i in range(cfg.eval.num_seeds)]
        keep = learner.weights if cfg.eval.get("keep_best", False) else None

        def validate(metrics: dict) -> None:
            learner.weights.eval()
            validate_and_select(learner.policy, learner.eval_config, eval_seeds, cfg.device, counters.frames, metrics,
                                counters, keep)
            learner.weights.train()

        def checkpoint() -> None:
            write_checkpoint(run_dir, record, counters, {**learner.state(), "run_info": run_info})

        total_frames = learner.total_frames
        if total_frames != cfg.collector.total_frames and resume is None:
            tqdm.write(f"collector.total_frames={cfg.collector.total_frames} rounded up to {total_frames} "
                       "(the run trains whole batches)")
        if not counters.history["eval"] and not stop.requested:  # the starting policy: a keep-best candidate
            metrics: dict[str, float] = {}
            validate(metrics)
            log_metrics(logger, metrics, counters.frames)
        next_eval = next_multiple(counters.frames, cfg.eval.every_frames)
        next_ckpt = next_multiple(counters.frames, cfg.checkpoint.every_frames)
        max_time_s = cfg.collector.get("max_train_time_s")
        stopped_early, batches_this_call = False, 0
        bar, quiet_bar = progress_bar(total_frames, counters.frames, progress)
        timeit.erase()
        counters.started = time.perf_counter()
        while counters.frames < total_frames:
            if stop.requested:  # a signal before this batch (during set-up or validation)
                checkpoint()
                return stopped_in_training(stop, run_dir, counters.frames, total_frames, logger)
            with timeit("collect"):
                data, frames = learner.collect()
            counters.frames += frames
            counters.batches += 1
            batches_this_call += 1
            metrics = learner.learn(data, counters)
            with timeit("log"):
                metrics.update({"train/updates": counters.updates, "train/frames_per_s": counters.frames_per_s()})
                if counters.frames >= next_eval or counters.frames >= total_frames:
                    validate(metrics)
                    next_eval = next_multiple(counters.frames, cfg.eval.every_frames)
                log_metrics(logger, metrics, counters.frames)
                bar.update(frames)
                bar.set_postfix({short: f"{metrics[k]:.3f}" for k, short in POSTFIX.items() if k in metrics})
            interrupted = stop.requested or (stop_after_batches is not None and batches_this_call >= stop_after_batches)
            if counters.frames >= next_ckpt or interrupted:
                checkpoint()
                next_ckpt = next_multiple(counters.frames, cfg.checkpoint.every_frames)
            if interrupted:
                return stopped_in_training(stop, run_dir, counters.frames, total_frames, logger)
            if max_time_s is not None and counters.train_time_s() > max_time_s:
                tqdm.write(f"stopping at {counters.frames} frames (collector.max_train_time_s={max_time_s}); "
                           "checkpoint and final evaluation follow")
                stopped_early = True
                break
        train_time_s = counters.train_time_s()
        checkpoint()
    except BaseException:
        stop.restore()
        raise
    finally:
        if library_log is not None:
            library_log()
        for b in (bar, quiet_bar):
            if b is not None:
                b.close()
        if learner is not None:
            learner.close()
    run_info.update({"frames": counters.frames, "updates": counters.updates, "train_time_s": train_time_s,
                     "loss": cfg.loss.name, "stopped_early": stopped_early, **learner.run_info()})
    if counters.best is not None:  # eval.keep_best: the best validation's weights are the run's policy
        run_info["selected"] = select_best(counters.best, learner.weights, record, learner.weights_key, run_dir)
    learner.weights.eval()
    return finish_run(learner.policy, learner.eval_config, cfg, cfg.device, run_dir, logger, counters.history,
                      run_info=run_info, title=learner.title, logged=learner.logged, signals=stop)

"""Each learner's config holds only what it reads.

The composed config (configs/dqn_train.yaml and its groups) carries every learner's sections; a run
keeps only the keys its learner reads (``Learner.config_keys``) and the runner's own (COMMON_KEYS):
the others are dropped before config.yaml is written, and a key given on the command line that the
learner does not read is refused in one line that names it (not ignored).
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf, open_dict

from uav_torchrl.training.phases import dotted, override_keys

# what the runner itself reads (training/runner.py, phases.py), for every learner
COMMON_KEYS = ("seed", "device", "num_threads", "resume", "env", "eval", "checkpoint", "logger", "loss.name",
               "collector.num_envs", "collector.frames_per_batch", "collector.total_frames",
               "collector.max_train_time_s")


def _covered(key: str, allowed: tuple[str, ...]) -> bool:
    """Whether dotted ``key`` lies inside an allowed prefix (or is a section holding one)."""
    return any(key == p or key.startswith(p + ".") or p.startswith(key + ".") for p in allowed)


def check_config_keys(cfg: DictConfig, learner_cls, command_line: list[str]) -> None:
    """Refuse a key of the ``command_line`` overrides that the learner does not read (one-line
    ValueError); drop the unread keys from cfg."""
    allowed = (*COMMON_KEYS, *learner_cls.config_keys)
    name = cfg.loss.name
    for key in override_keys(command_line):
        if not _covered(key, allowed):
            reads = ", ".join(sorted({p.split(".")[0] for p in learner_cls.config_keys}))
            raise ValueError(f"{key}: not read by loss={name} (it reads {reads} and the common settings); "
                             "remove it from the command line")
    tree = OmegaConf.to_container(cfg, resolve=False)
    with open_dict(cfg):
        for leaf in dotted(tree):
            if not _covered(leaf, allowed):
                *parents, last = leaf.split(".")
                node = OmegaConf.select(cfg, ".".join(parents)) if parents else cfg
                if node is not None and last in node:
                    del node[last]
        for section in [k for k, v in cfg.items() if isinstance(v, DictConfig) and len(v) == 0 and not _covered(k, allowed)]:
            del cfg[section]

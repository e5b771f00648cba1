"""Each learner's config holds only what it reads.

The composed config (configs/dqn_train.yaml and its groups) carries every learner's sections; a run
keeps only the keys its learner reads (``Learner.config_keys``) and the runner's own (COMMON_KEYS):
the others are dropped before config.yaml is written, and a key given on the command line that the
learner does not read is refused in one line that names it (not ignored).
"""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

# what the runner itself reads (training/runner.py, phases.py), for every learner
COMMON_KEYS = ("seed", "device", "num_threads", "resume", "env", "eval", "checkpoint", "logger", "loss.name",
               "collector.num_envs", "collector.frames_per_batch", "collector.total_frames",
               "collector.max_train_time_s")


def _covered(key: str, allowed: tuple[str, ...]) -> bool:
    """Whether dotted ``key`` lies inside an allowed prefix (or is a section holding one)."""
    return any(key == p or key.startswith(p + ".") or p.startswith(key + ".") for p in allowed)


def _leaves(tree: Any, prefix: str = "") -> list[str]:
    if not isinstance(tree, dict) or not tree:
        return [prefix]
    return [leaf for k, v in tree.items() for leaf in _leaves(v, f"{prefix}.{k}" if prefix else str(k))]


def override_keys(overrides: list[str]) -> list[str]:
    """The keys of Hydra override strings ("+a.b=1" -> "a.b"), Hydra's own left out."""
    keys = (o.lstrip("~+").split("=", 1)[0] for o in overrides)
    return [k for k in keys if not (k == "hydra" or k.startswith("hydra."))]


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
        for leaf in _leaves(tree):
            if not _covered(leaf, allowed):
                *parents, last = leaf.split(".")
                node = OmegaConf.select(cfg, ".".join(parents)) if parents else cfg
                if node is not None and last in node:
                    del node[last]
        for section in [k for k, v in cfg.items() if isinstance(v, DictConfig) and len(v) == 0 and not _covered(k, allowed)]:
            del cfg[section]

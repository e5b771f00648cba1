"""Command-line helpers: ``key=value`` arguments for the argparse tools, and the one error style.

``run_or_exit`` turns a config or input error into one line ``error: ...`` on stderr and exit code 2
(every recipe); ``fail(key, value, why)`` raises such an error.

``key=value`` arguments for the argparse tools (bench scripts, ``python -m uav_torchrl.ddpg.compare``):

The Hydra recipes take ``num_threads=2 seeds=5``; ``keyvalue_argv`` lets the argparse tools take the
same words: ``name=value`` becomes ``--name value`` (underscores as dashes) and ``name=[a,b]``
becomes ``--name a b``. Options written ``--name value`` keep working. With ``options`` (the
parser's option strings), a ``name=value`` that names no option is kept as it is: bench_train
passes such words on as Hydra overrides (``model=navigator``).
"""

from __future__ import annotations

import argparse
import inspect
import os
import re
import shutil
import sys
from collections.abc import Mapping
from typing import Any, Callable, NoReturn, TypeVar

T = TypeVar("T")

_KEY = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)=(.*)$", re.S)


def keyvalue_argv(argv: list[str], options: set[str] | None = None) -> list[str]:
    out: list[str] = []
    for token in argv:
        m = _KEY.match(token)
        if m is None:
            out.append(token)
            continue
        key, value = m.group(1).replace("_", "-"), m.group(2)
        if options is not None and f"--{key}" not in options:
            out.append(token)
            continue
        values = [v.strip() for v in value[1:-1].split(",") if v.strip()] if value.startswith("[") and value.endswith("]") else [value]
        if value.lower() in ("true", "false"):  # a flag: name=true -> --name, name=false -> nothing
            out += [f"--{key}"] if value.lower() == "true" else []
        else:
            out += [f"--{key}", *values]
    return out


# --------------------------------------------------------------------------- one error style
def input_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean a bad config or input (not a bug): ValueError, a missing file, YAML
    that does not parse, and OmegaConf's and Hydra's config errors."""
    import yaml
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    return ValueError, FileNotFoundError, IsADirectoryError, yaml.YAMLError, OmegaConfBaseException, HydraException


def error_line(exc: BaseException) -> str:
    """One line for an input error: its message and (for wrapped errors) its cause's, newlines folded."""
    parts = [str(exc)]
    cause = exc.__cause__ or exc.__context__
    if cause is not None and str(cause) and str(cause) not in parts[0]:
        parts.append(str(cause))
    if isinstance(exc, FileNotFoundError) and exc.filename and str(exc.filename) not in parts[0]:
        parts = [f"{exc.strerror or 'no such file'}: {exc.filename}"]
    text = "; ".join(p.strip() for p in parts if p.strip()).split("Config search path:")[0]  # Hydra's appendix
    typo = re.match(r"Could not override '([^'.]+)'\.\s+To append to your config use \+([^;\s]+)", text)
    if typo:  # a top-level key the recipe does not have: Hydra's advice to add it with + would add an unread key
        return f"error: {typo.group(2)}: not a key of this recipe (a typo? + would add a key that nothing reads)"
    return "error: " + " ".join(line.strip() for line in text.splitlines() if line.strip())


def exit_on(exc: BaseException) -> NoReturn:
    """Print ``error_line(exc)`` on stderr and exit with code 2."""
    _drop_empty_hydra_run_dir()
    print(error_line(exc), file=sys.stderr, flush=True)
    sys.exit(2)


def run_or_exit(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``; an input error (``input_errors``) becomes one line on stderr and exit code 2.

    Every recipe runs its work through it twice: ``run_or_exit(main)`` around the ``@hydra.main``
    function (it sets HYDRA_FULL_ERROR=1 so that Hydra raises its own errors, a bad override or an
    unknown config, instead of printing a report), and ``run_or_exit(work, cfg)`` inside it (so that
    Hydra adds no line of its own; the run folder Hydra made is removed when it holds only .hydra/)."""
    os.environ.setdefault("HYDRA_FULL_ERROR", "1")
    try:
        return fn(*args, **kwargs)
    except input_errors() as exc:
        exit_on(exc)


def _drop_empty_hydra_run_dir() -> None:
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized():
        run_dir = HydraConfig.get().runtime.output_dir
        if os.path.isdir(run_dir) and all(
            name == ".hydra" or (name.endswith(".log") and os.path.getsize(os.path.join(run_dir, name)) == 0)
            for name in os.listdir(run_dir)
        ):  # nothing but Hydra's own files: the run did not start
            shutil.rmtree(run_dir)


def fail(key: str, value: Any, why: str) -> NoReturn:
    """Raise the one-line input error ``key=value: why``."""
    raise ValueError(f"{key}={value!r}: {why}")


def integer(key: str, value: Any, low: int) -> int:
    """``value`` as an int >= ``low``, or the one-line error naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, str)) or not str(value).lstrip("-").isdigit():
        fail(key, value, f"must be an integer >= {low}")
    if int(value) < low:
        fail(key, value, f"must be >= {low}")
    return int(value)


def check_options(key: str, options: Any, fn: Callable[..., Any]) -> None:
    """``options`` (the config's ``key``) must be a mapping of keyword arguments that ``fn`` takes."""
    if not isinstance(options, Mapping):
        fail(key, options, "must be a mapping of options")
    params = inspect.signature(fn).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    allowed = sorted(n for n, p in params.items() if p.kind is not inspect.Parameter.POSITIONAL_ONLY)
    for name, value in options.items():
        if name not in allowed:
            fail(f"{key}.{name}", value, f"not an option of {getattr(fn, '__name__', fn)}; allowed: {allowed}")


def checked_env_config(fields: Mapping[str, Any] | None) -> Any:
    """``UAVEnvConfig.paper(**fields)``, its floor-plan file loaded too, so that a bad value or plan is
    refused in one line before any long work (not when the first env is built)."""
    from uav_torchrl.envs import UAVEnvConfig
    from uav_torchrl.world import load_floorplan

    config = UAVEnvConfig.paper(**dict(fields or {}))
    if config.floorplan != "generated":
        load_floorplan(config.floorplan, config.area_m, config.grid_size)
    return config


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the one error style: a usage error is one line ``error: ...`` and exit code 2."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {message} (see --help)", file=sys.stderr, flush=True)
        sys.exit(2)

"""Plug-ins by import path: ``loss.name=pkg.module:build`` or ``model.name=pkg.module:build``."""

from __future__ import annotations

import importlib
from typing import Any


def import_object(path: str, key: str, also: type | None = None) -> Any:
    """The callable (or instance of ``also``) at ``path`` ("pkg.module:attribute"); a one-line
    ValueError naming ``key`` otherwise."""
    module, _, attr = path.partition(":")
    try:
        target = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as exc:
        raise ValueError(f"{key}={path!r}: cannot import it ({type(exc).__name__}: {exc}); "
                         "the module must be importable, e.g. PYTHONPATH=. for a file in this folder") from None
    if not callable(target) and not (also is not None and isinstance(target, also)):
        raise ValueError(f"{key}={path!r}: not callable ({type(target).__name__})")
    return target

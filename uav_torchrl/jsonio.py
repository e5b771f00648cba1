"""Standard JSON out: no ``NaN`` / ``Infinity`` (they become ``null``), written atomically.

``dump_json(obj, path)`` is what every writer in the project uses; ``jsonable(obj)`` is the mapping
alone (for ``json.dumps`` to the terminal).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Callable


def jsonable(obj: Any, default: Callable[[Any], Any] | None = None) -> Any:
    """``obj`` with non-finite floats as None, tuples as lists, numpy / torch scalars and arrays as
    Python numbers and lists, paths as strings; other objects go through ``default`` (then mapped
    again) or raise TypeError."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k) if not isinstance(k, (str, int, float, bool)) else k: jsonable(v, default) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, default) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy / torch scalars and arrays
        return jsonable(obj.tolist(), default)
    if default is not None:
        return jsonable(default(obj))
    raise TypeError(f"not JSON-serialisable: {type(obj).__name__}")


def dump_json(obj: Any, path: str | os.PathLike, *, indent: int | None = 2,
              default: Callable[[Any], Any] | None = None) -> Path:
    """Write ``jsonable(obj)`` to ``path`` as standard JSON (``allow_nan=False``) via a temporary file
    and an atomic rename; returns the path."""
    path = Path(path)
    text = json.dumps(jsonable(obj, default), indent=indent, allow_nan=False)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text + "\n")
    os.replace(tmp, path)
    return path

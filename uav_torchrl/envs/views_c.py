"""The CPU kernel of the egocentric views (``views_kernel.c``), compiled on first use and loaded with ctypes.

``local_views`` uses it for float32 states on the CPU; it falls back to its tensor path (the one it
uses on GPUs) where no C compiler is found or the build fails (one warning), or where
``UAV_TORCHRL_VIEWS=torch`` is set. Both give the same views bit for bit (tests/test_views.py). The
library is built once per source, compiler and machine into ``$UAV_TORCHRL_CACHE`` (default
``~/.cache/uav_torchrl``), with ``$CC`` (default ``cc``), in about a second; concurrent first uses
(parallel sweeps) each build to a temporary file and rename it into place.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import torch


SOURCE = Path(__file__).with_name("views_kernel.c")
FLAGS = ("-O3", "-std=c11", "-shared", "-fPIC", "-pthread", "-ffp-contract=off")  # no -march=native: one build serves a cluster's nodes
_library: ctypes.CDLL | None | bool = False  # False: not tried yet


def library() -> ctypes.CDLL | None:
    """The loaded kernel, or None where it is switched off or cannot be built (warned once)."""
    global _library
    if _library is False:
        _library = None if os.environ.get("UAV_TORCHRL_VIEWS", "").lower() == "torch" else _build_and_load()
    return _library


def _build_and_load() -> ctypes.CDLL | None:
    compiler = shutil.which(os.environ.get("CC", "cc"))
    if compiler is None:
        warnings.warn("no C compiler (cc or $CC) found: the egocentric views use their tensor path, about 2x slower on the CPU",
                      stacklevel=3)
        return None
    source = SOURCE.read_bytes()
    tag = hashlib.sha256(source + " ".join((compiler, *FLAGS, platform.machine(), platform.system())).encode()).hexdigest()[:16]
    cache = Path(os.environ.get("UAV_TORCHRL_CACHE", Path.home() / ".cache" / "uav_torchrl"))
    target = cache / f"views_kernel-{tag}.so"
    try:
        if not target.exists():
            cache.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=cache) as work:
                built = Path(work) / target.name
                subprocess.run([compiler, *FLAGS, "-o", str(built), str(SOURCE), "-lm"], check=True, capture_output=True, text=True)
                os.replace(built, target)
        lib = ctypes.CDLL(str(target))
    except (OSError, subprocess.CalledProcessError) as error:
        detail = getattr(error, "stderr", "") or str(error)
        warnings.warn(f"the views kernel did not build ({detail.strip()[:300]}): the egocentric views use their tensor path",
                      stacklevel=3)
        return None
    lib.local_views.restype = ctypes.c_int
    lib.local_views.argtypes = [ctypes.c_void_p] * 7 + [ctypes.c_int] * 11 + [ctypes.c_float] * 2 + [ctypes.c_void_p] * 2
    return lib


def fill_views(lib: ctypes.CDLL, tables, walls, position_m, covered_count, steps, link_map, plan_index, view, coarse) -> None:
    """Writes view [N, K, 3, S, S] and coarse [N, K, 5, Sc, Sc] (contiguous float32, CPU) from the compact
    state, as views.local_views's tensor path does (same arguments; walls: the tables' padded wall
    rasters as float32 [P, N + 2h, N + 2h], kept by the caller), on torch's number of threads."""
    t = tables
    nb, k = position_m.shape[:2]
    plan = plan_index.reshape(nb).long().contiguous()  # each in [0, P): checked by local_views
    args = [x.contiguous() for x in (walls, t.coarse_walls, position_m.float(), plan, covered_count.float(),
                                     link_map.float(), steps.reshape(nb).float())]
    side = t.fine_cells + 2 * (t.view_size // 2)
    failed = lib.local_views(
        *(x.data_ptr() for x in args), nb, k, side, t.view_size, t.coarse_size, t.grid_size,
        t.pool, (t.fine_cells - 1) // t.grid_size, t.coarse_walls.shape[-1], t.num_uavs, torch.get_num_threads(),
        t.cell_m, t.zone_m,
        view.data_ptr(), coarse.data_ptr())
    if failed:
        raise MemoryError("the views kernel could not allocate its scratch memory")

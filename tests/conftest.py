"""Shared fixtures for the physics, world and env tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
import yaml

# The reference machine has 2 cores; more intra-op threads than cores costs 2-6x.
torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))

CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="CUDA is not available")
DEVICES = ["cpu", pytest.param("cuda", marks=CUDA)]


@pytest.fixture(params=DEVICES)
def device(request) -> torch.device:
    """Every device the physics must run on: the CPU, and CUDA where there is one."""
    return torch.device(request.param)


@pytest.fixture
def write_floorplan(tmp_path: Path):
    """Write a floor plan to tmp_path: a dict is dumped as YAML, a str is written verbatim."""
    counter = iter(range(1_000_000))

    def write(content, name: str | None = None) -> str:
        path = tmp_path / f"{name or f'plan{next(counter)}'}.yaml"
        path.write_text(content if isinstance(content, str) else yaml.safe_dump(content))
        return str(path)

    return write

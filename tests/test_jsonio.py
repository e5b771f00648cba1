"""dump_json writes standard JSON: non-finite floats become null, and the file is parsed by a strict reader."""

import json
import math

import numpy as np
import pytest
import torch

from uav_torchrl.jsonio import dump_json, jsonable


def _strict_load(path):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")
    return json.loads(path.read_text(), parse_constant=refuse)


def test_non_finite_floats_become_null(tmp_path):
    obj = {"a": float("nan"), "b": [1.5, float("inf"), -math.inf], "c": {"d": np.float64("nan")}, "e": (1, 2)}
    out = _strict_load(dump_json(obj, tmp_path / "m.json"))
    assert out == {"a": None, "b": [1.5, None, None], "c": {"d": None}, "e": [1, 2]}


def test_numpy_and_torch_values(tmp_path):
    obj = {"i": np.int64(3), "t": torch.tensor([0.5, float("nan")]), "s": torch.tensor(2.0), "p": tmp_path}
    out = _strict_load(dump_json(obj, tmp_path / "m.json"))
    assert out == {"i": 3, "t": [0.5, None], "s": 2.0, "p": str(tmp_path)}


def test_unknown_type_needs_default(tmp_path):
    with pytest.raises(TypeError):
        jsonable(object())
    assert jsonable({"x": object()}, default=lambda o: "obj") == {"x": "obj"}


def test_atomic_replace_leaves_no_temporary(tmp_path):
    path = tmp_path / "m.json"
    path.write_text("old")
    dump_json({"v": 1}, path)
    assert _strict_load(path) == {"v": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]

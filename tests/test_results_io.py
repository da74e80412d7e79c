"""results_io: atomic JSON writes keep the old file on failure and leave no temporary file."""

import json

import numpy as np
import pytest

from kangaroo_mjx.results_io import json_text, write_json_atomic


def test_writes_creates_folders_and_leaves_no_tmp(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    write_json_atomic(target, {"x": 1.5, "ok": True})
    assert json.loads(target.read_text()) == {"x": 1.5, "ok": True}
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.json"]


def test_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "out.json"
    write_json_atomic(target, {"run": 1})
    with pytest.raises(TypeError):
        write_json_atomic(target, {"run": 2, "bad": object()})
    assert json.loads(target.read_text()) == {"run": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_non_finite_floats_are_written_as_null(tmp_path):
    obj = {"a": float("nan"), "b": [1.0, float("inf"), np.float32(-np.inf)],
           "c": (np.float64(2.5), np.int64(3), np.bool_(True)), "d": {"e": -float("inf")}}
    want = {"a": None, "b": [1.0, None, None], "c": [2.5, 3, True], "d": {"e": None}}
    text = json_text(obj)
    assert "NaN" not in text and "Infinity" not in text
    # the standard library's strict parser refuses NaN/Infinity tokens when told to
    assert json.loads(text, parse_constant=_refuse) == want
    target = tmp_path / "out.json"
    write_json_atomic(target, obj)
    assert json.loads(target.read_text(), parse_constant=_refuse) == want


def _refuse(token):
    raise ValueError(f"non-standard JSON token {token}")

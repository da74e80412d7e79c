"""results_io: atomic JSON writes keep the old file on failure and leave no temporary file."""

import json

import pytest

from kangaroo_mjx.results_io import write_json_atomic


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

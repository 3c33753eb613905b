"""Atomic output: a failed write leaves the old file and no partial file behind."""
import json

import numpy as np
import pytest

from scorelm.atomic import atomic_path, write_json


def test_write_json_serialises_numpy_values_and_paths(tmp_path):
    target = tmp_path / "sub" / "r.json"
    write_json(target, {"a": np.int64(3), "b": np.float32(0.5), "c": np.arange(3), "p": tmp_path})
    assert json.loads(target.read_text()) == {"a": 3, "b": 0.5, "c": [0, 1, 2], "p": str(tmp_path)}
    assert [f.name for f in target.parent.iterdir()] == ["r.json"]


def test_a_failure_inside_the_block_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    target = tmp_path / "r.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert [f.name for f in tmp_path.iterdir()] == ["r.json"]


def test_an_unserialisable_value_writes_nothing(tmp_path):
    with pytest.raises(TypeError, match="not JSON serialisable: object"):
        write_json(tmp_path / "r.json", {"x": object()})
    assert list(tmp_path.iterdir()) == []

"""The restricted unpickler: numpy arrays and plain containers load, anything that would run code is refused."""

from __future__ import annotations

import os
import pickle

import numpy as np
import pytest

from md3d.data.curation import safe_pickle
from md3d.errors import DataError


class _RunsCode:
    def __reduce__(self):
        return (os.system, ("touch PWNED",))


class _Evals:
    def __reduce__(self):
        return (eval, ("__import__('os').getcwd()",))


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_numpy_and_containers_round_trip(protocol):
    data = {"full_state": np.arange(14, dtype=np.float64).reshape(2, 7), "t": np.float32(1.5), "n": np.int64(3),
            "list": [1, 2.0, "a", b"\x00b", None, True], "tuple": (1, (2,)), "set": {1, 2}, "dt": np.dtype("<f4")}
    out = safe_pickle.loads(pickle.dumps(data, protocol=protocol))
    np.testing.assert_array_equal(out["full_state"], data["full_state"])
    assert out["t"] == np.float32(1.5) and out["n"] == 3 and out["list"] == data["list"]
    assert out["tuple"] == (1, (2,)) and out["set"] == {1, 2} and out["dt"] == np.dtype("<f4")


@pytest.mark.parametrize("payload", [_RunsCode(), _Evals(), [1, {"x": _RunsCode()}]])
def test_refuses_pickles_that_would_run_code(payload, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blob = pickle.dumps(payload)
    with pytest.raises(DataError, match="refusing to load global"):
        safe_pickle.loads(blob)
    path = tmp_path / "obs_dict.pkl"
    path.write_bytes(blob)
    with pytest.raises(DataError, match="obs_dict.pkl"):
        safe_pickle.load(path)
    assert not (tmp_path / "PWNED").exists()


def test_refuses_other_classes_and_garbage():
    from collections import Counter

    with pytest.raises(DataError, match="collections.Counter"):
        safe_pickle.loads(pickle.dumps(Counter("ab")))
    with pytest.raises(DataError, match="not a readable pickle"):
        safe_pickle.loads(b"not a pickle")


def test_load_npy_object_array_goes_through_the_restricted_unpickler(tmp_path):
    good = tmp_path / "out.npy"
    np.save(good, np.array([{"a": np.ones(3)}, {"a": np.zeros(2)}], dtype=object), allow_pickle=True)
    arr = safe_pickle.load_npy(good)
    assert arr.shape == (2,) and arr[0]["a"].sum() == 3
    plain = tmp_path / "plain.npy"
    np.save(plain, np.arange(5))
    assert safe_pickle.load_npy(plain).tolist() == [0, 1, 2, 3, 4]
    bad = tmp_path / "bad.npy"
    np.save(bad, np.array([_RunsCode(), 1], dtype=object), allow_pickle=True)
    with pytest.raises(DataError, match="refusing"):
        safe_pickle.load_npy(bad)

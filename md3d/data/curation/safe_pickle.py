"""A restricted unpickler for pickles that come from outside (Bridge's obs_dict.pkl, policy_out.pkl, out.npy).

`pickle.load` runs whatever callable a pickle names, so a downloaded pickle can execute code. This
unpickler resolves only the globals needed to rebuild numpy arrays, numpy scalars and dtypes; plain
containers (dict, list, tuple, set, str, bytes, numbers, bool, None) need no globals at all. Any other
global (``os.system``, ``builtins.eval``, a class of some library, ...) is refused with a `DataError`
before anything is called.
"""

from __future__ import annotations

import io
import os
import pickle
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import DataError


def _allowed_globals() -> dict[tuple[str, str], Any]:
    """The (module, name) pairs a pickle may reference, mapped to the objects they stand for."""
    from numpy._core import multiarray, numeric

    allowed: dict[tuple[str, str], Any] = {
        ("collections", "OrderedDict"): OrderedDict,
        ("builtins", "set"): set,
        ("builtins", "frozenset"): frozenset,
        ("builtins", "bytearray"): bytearray,
        ("builtins", "complex"): complex,
        ("builtins", "slice"): slice,
        ("numpy", "ndarray"): np.ndarray,
        ("numpy", "dtype"): np.dtype,
    }
    # numpy >= 2 pickles name numpy._core, numpy 1.x pickles name numpy.core: accept both spellings.
    for mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
        allowed[(mod, "_reconstruct")] = multiarray._reconstruct
        allowed[(mod, "scalar")] = multiarray.scalar
    for mod in ("numpy.core.numeric", "numpy._core.numeric"):
        allowed[(mod, "_frombuffer")] = numeric._frombuffer  # protocol-5 pickles of arrays
    # Protocol-2 pickles written by Python 3 store bytes as _codecs.encode(text, "latin1").
    allowed[("_codecs", "encode")] = _latin1_encode
    return allowed


def _latin1_encode(text: str, encoding: str = "latin1") -> bytes:
    """Stand-in for `_codecs.encode` that only performs the latin-1 encoding pickles use for bytes."""
    if encoding not in ("latin1", "latin-1", "iso-8859-1"):
        raise DataError(f"refusing _codecs.encode with encoding {encoding!r}")
    return text.encode("latin1")


class RestrictedUnpickler(pickle.Unpickler):
    """An Unpickler that admits only numpy arrays/scalars/dtypes and plain containers."""

    _ALLOWED: dict[tuple[str, str], Any] | None = None

    def find_class(self, module: str, name: str) -> Any:
        """Resolve a global only if it is on the allow-list; otherwise raise DataError."""
        if RestrictedUnpickler._ALLOWED is None:
            RestrictedUnpickler._ALLOWED = _allowed_globals()
        if module == "__builtin__":  # protocol 0/1 pickles spell builtins the Python 2 way
            module = "builtins"
        try:
            return RestrictedUnpickler._ALLOWED[(module, name)]
        except KeyError:
            raise DataError(
                f"refusing to load global {module}.{name} (only numpy arrays and plain containers "
                "are allowed)"
            ) from None

    def persistent_load(self, pid: Any) -> Any:
        """Refuse persistent ids (they would need a resolver we do not trust)."""
        raise DataError("persistent ids are not allowed")


def loads(data: bytes, *, what: str = "pickle") -> Any:
    """Unpickle `data` with the restricted unpickler; `what` names the source in error messages."""
    try:
        return RestrictedUnpickler(io.BytesIO(data), encoding="latin1").load()
    except DataError as exc:
        raise DataError(f"{what}: {exc}") from None
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError, IndexError) as exc:
        raise DataError(f"{what}: not a readable pickle ({type(exc).__name__}: {exc})") from exc


def load(path: str | os.PathLike) -> Any:
    """Read and unpickle the file at `path` with the restricted unpickler."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"pickle: no such file {p}")
    return loads(p.read_bytes(), what=str(p))


def load_npy(path: str | os.PathLike) -> np.ndarray:
    """Load a `.npy` file; object arrays (pickled payload) go through the restricted unpickler."""
    p = Path(path)
    if not p.is_file():
        raise DataError(f"npy: no such file {p}")
    with p.open("rb") as f:
        try:
            version = np.lib.format.read_magic(f)
            reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = reader(f)
        except ValueError as exc:
            raise DataError(f"{p}: not a .npy file ({exc})") from exc
        if not dtype.hasobject:
            f.seek(0)
            return np.load(f, allow_pickle=False)
        obj = loads(f.read(), what=str(p))
    arr = np.asarray(obj) if not isinstance(obj, np.ndarray) else obj
    if fortran and arr.ndim > 1:
        arr = np.asfortranarray(arr)
    return arr.reshape(shape) if arr.size == int(np.prod(shape)) else arr

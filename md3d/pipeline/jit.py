"""numba's compiled kernels: a one-line notice before they compile on first use, and a warm-up for install.

    python -m md3d.pipeline.jit      # compile every kernel into numba's cache (`make install` runs it)
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

KERNEL_MODULES = ("md3d.perception._kernels", "md3d.planning.astar", "md3d.planning.sdf", "md3d.planning.optimize")
_announced = False


def dispatchers() -> Iterator[Any]:
    """Every numba dispatcher (njit function) of md3d's kernel modules."""
    import importlib

    from numba.core.registry import CPUDispatcher

    for name in KERNEL_MODULES:
        module = importlib.import_module(name)
        for value in vars(module).values():
            if isinstance(value, CPUDispatcher) and value.__module__ == name:
                yield value


def _cached(dispatcher: Any) -> bool:
    """True when the kernel is compiled in this process or numba's cache holds an index for it."""
    if dispatcher.signatures:
        return True
    cache = getattr(dispatcher, "_cache", None)
    index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
    if index is None:  # no file cache (cache=False or another numba layout): cannot tell, stay quiet
        return True
    import os

    return os.path.isfile(index)


def needs_compiling() -> list[str]:
    """Names of the kernels numba would compile on their first call (not in its cache yet)."""
    return [d.py_func.__name__ for d in dispatchers() if not _cached(d)]


def compile_notice(stream: Any = None) -> bool:
    """When kernels are missing from numba's cache: print one line, then compile them all (`warm`), so the
    notice is printed once per cache, not once per run; True when it compiled."""
    global _announced
    if _announced:
        return False
    _announced = True
    missing = needs_compiling()
    if not missing:
        return False
    out = stream or sys.stderr
    print(f"md3d: numba is compiling {len(missing)} planning/perception kernels on first use (about 20-60 s, "
          "once; cached afterwards; `make install` compiles them ahead) ...", file=out, flush=True)
    print(f"md3d: kernels compiled in {warm():.1f} s", file=out, flush=True)
    return True


@contextlib.contextmanager
def compile_clock() -> Iterator[list[float]]:
    """Yield a one-item list that holds, after the block, the seconds numba spent compiling inside it (a
    kernel missing from a stale cache compiles on first call, whatever `compile_notice` saw)."""
    from numba.core import event

    spent = [0.0]
    with event.install_timer("numba:compile", lambda seconds: spent.__setitem__(0, float(seconds))):
        yield spent


def warm() -> float:
    """Compile (or load) every kernel by perceiving and planning the built-in demo scene; the seconds it took."""
    import numpy as np

    from md3d.perception import perceive
    from md3d.perception.plane import ransac_plane
    from md3d.perception.segmenters.prompts import split_piece
    from md3d.pipeline.inputs import demo_inputs
    from md3d.planning.planner import warmup
    from md3d.planning.sdf import sample_sdf

    t0 = time.perf_counter()
    inputs = demo_inputs()
    holed = np.array(inputs.scene_arrays["depth"], dtype=np.float32)
    holed[::4, ::4] = 0.0  # a sensor's missing readings: the segmenter's hole-filling kernels run too
    for source in ("SyntheticSource", "DepthSource"):  # the demo's path and a measured depth map's (own images)
        arrays = inputs.scene_arrays if source == "SyntheticSource" else {
            "depth": holed, "intrinsics": inputs.scene_arrays["K"], "depth_scale": 1.0}
        perceive(inputs.image, {"_target_": f"md3d.perception.sources.{source}", **arrays}, inputs.clicks)
    warmup()
    sample_sdf(np.zeros((4, 4, 4), np.float32), np.ones((1, 3)))
    rng = np.random.default_rng(0)  # RANSAC plane fits (fit_planes) are not on the demo's path
    ransac_plane(np.c_[rng.random((32, 2)), np.zeros(32)], 0.01, 4, rng)
    piece = np.zeros((8, 8), bool)  # a click that splits a piece (its shortest-path kernel)
    piece[2:6, 1:7] = True
    split_piece(piece, rng.random((8, 8, 3)).astype(np.float32), [(1, 2)], [(6, 5)])
    return time.perf_counter() - t0


@dataclass
class WarmOptions:
    """`python -m md3d.pipeline.jit` takes no options (`--help` says so)."""


if __name__ == "__main__":
    from md3d.utils.cli import parse_overrides

    parse_overrides(None, WarmOptions(), "python -m md3d.pipeline.jit", __doc__.splitlines()[0])
    compile_notice()
    print(f"md3d: numba kernels ready in {warm():.1f} s (missing from the cache now: {needs_compiling() or 'none'})")

"""Planning benchmark: md3d.planning against the plain reference (heapq A*, torch-autograd Adam), one thread.

    python benchmarks/bench_planning.py [--repeats 5] [--quick]

Scenes: tabletop 64^3 (table, object, wall between object and target), cluttered 64^3 and 128^3 (~20%
random boxes plus a wall; see md3d.planning.scenes.cluttered_scene). Prints the median time of each stage
for both implementations and their ratio; numba's compile time (into a fresh cache) is reported apart.
"""

from __future__ import annotations

import os
import tempfile

# single-threaded and a fresh numba cache, so the compile time is measured too (before numba is imported)
for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"
os.environ["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="md3d-bench-numba-")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

STAGES = ("sdf", "astar", "optimize", "retime", "total")
TARGETS_MS = {"tabletop 64^3": 50, "cluttered 64^3": 150, "cluttered 128^3": 1000}


def _scenes(quick: bool):
    from md3d.planning.scenes import cluttered_scene, tabletop_scene

    yield "tabletop 64^3", tabletop_scene(64, seed=0)
    yield "cluttered 64^3", cluttered_scene(64, seed=0)
    if not quick:
        yield "cluttered 128^3", cluttered_scene(128, seed=0)


def _median(runs: list[dict[str, float]]) -> dict[str, float]:
    return {k: statistics.median(r[k] for r in runs) * 1e3 for k in STAGES}


@contextlib.contextmanager
def _cpu_clock():
    """Make the planner's stage timings read this thread's CPU time instead of the wall clock."""
    from md3d.planning import planner

    original = planner.time
    planner.time = types.SimpleNamespace(perf_counter=time.thread_time)
    try:
        yield
    finally:
        planner.time = original


def main() -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs per scene for md3d (median)")
    parser.add_argument("--ref-repeats", type=int, default=3, help="runs per scene for the reference (median)")
    parser.add_argument("--quick", action="store_true", help="skip the 128^3 scene")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(1)
    from reference_planner import reference_plan

    from md3d.planning import PlannerConfig, plan_pick_and_place
    from md3d.planning.planner import object_geometry, warmup
    from md3d.planning.polyline import path_length

    print("compiling numba kernels into a fresh cache ...", flush=True)
    t0 = time.perf_counter()
    compile_s = warmup()
    cached_s = warmup()
    print(f"numba compile (fresh cache, all kernels): {compile_s:.2f} s; warm call after: {cached_s * 1e3:.1f} ms "
          f"(total {time.perf_counter() - t0:.2f} s)", flush=True)
    print(f"each scene: md3d {args.repeats}x wall + {args.repeats}x CPU clock, then the reference "
          f"{args.ref_repeats}x (pure Python, seconds each); rows print as each scene finishes\n", flush=True)
    print("| scene | stage | md3d wall (ms) | md3d CPU (ms) | reference wall (ms) | reference CPU (ms) "
          "| speed-up (wall) | speed-up (CPU) |", flush=True)
    print("|---|---|---:|---:|---:|---:|---:|---:|", flush=True)
    cfg = PlannerConfig.shipped()
    rows = []
    for name, s in _scenes(args.quick):
        occupancy = s.grid.occupied.mean()
        ours_wall, ours_cpu = [], []
        for _ in range(args.repeats):
            plan = plan_pick_and_place(s.grid, s.start, s.grasp, s.place, 49, s.object_voxels, cfg)
            ours_wall.append(plan.timings)
        with _cpu_clock():
            for _ in range(args.repeats):
                ours_cpu.append(plan_pick_and_place(s.grid, s.start, s.grasp, s.place, 49, s.object_voxels,
                                                    cfg).timings)
        centre, radius = object_geometry(s.grid, s.object_voxels, s.grasp)
        carry = radius + float(np.linalg.norm(centre - s.grasp)) / s.grid.voxel_size
        refs = []
        for k in range(args.ref_repeats):
            print(f"  ({name}: reference run {k + 1}/{args.ref_repeats} ...)", file=sys.stderr, flush=True)
            refs.append(reference_plan(s.grid, s.start, s.grasp, s.place, 49, s.object_voxels, cfg, carry))
        ref = refs[-1]
        same = all(
            abs(path_length(a) - path_length(b)) <= 1e-6 * max(1.0, path_length(b))
            for a, b in zip(plan.initial_paths, ref["initial_paths"], strict=True)
        )
        gap = max(
            float(np.abs(a - b).max()) / s.grid.voxel_size
            for a, b in zip(plan.optimized_paths, ref["optimized_paths"], strict=True)
        )
        r = dict(name=name, occupancy=occupancy, ours=_median(ours_wall), ours_cpu=_median(ours_cpu),
                 ref=_median([r["timings"] for r in refs]), ref_cpu=_median([r["cpu"] for r in refs]),
                 same=same, gap=gap, notes=plan.adjustments)
        rows.append(r)
        for k in STAGES:
            label = f"{r['name']} ({r['occupancy']:.0%} occupied)" if k == "sdf" else ""
            wall = r["ref"][k] / max(r["ours"][k], 1e-9)
            cpu = r["ref_cpu"][k] / max(r["ours_cpu"][k], 1e-9)
            print(f"| {label} | {k} | {r['ours'][k]:.1f} | {r['ours_cpu'][k]:.1f} | {r['ref'][k]:.1f} "
                  f"| {r['ref_cpu'][k]:.1f} | {wall:.1f}x | {cpu:.1f}x |", flush=True)

    print()
    for r in rows:
        target = TARGETS_MS[r["name"]]
        wall_ok, cpu_ok = ("meets" if r[k]["total"] <= target else "MISSES" for k in ("ours", "ours_cpu"))
        print(f"{r['name']}: total {r['ours']['total']:.1f} ms wall ({wall_ok}), "
              f"{r['ours_cpu']['total']:.1f} ms CPU ({cpu_ok}) against the {target} ms "
              f"target; {r['ref']['total'] / r['ours']['total']:.1f}x the reference (wall); A* path lengths "
              f"equal: {r['same']}; max |optimised - reference| {r['gap']:.2g} voxels"
              + (f"; notes: {r['notes']}" if r["notes"] else ""))
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the end (wall times stretch "
          "when other processes share the cores; CPU times much less)")


if __name__ == "__main__":
    main()

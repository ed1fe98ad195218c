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
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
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

    t0 = time.perf_counter()
    compile_s = warmup()
    cached_s = warmup()
    print(f"numba compile (fresh cache, all kernels): {compile_s:.2f} s; warm call after: {cached_s * 1e3:.1f} ms "
          f"(total {time.perf_counter() - t0:.2f} s)")
    cfg = PlannerConfig()
    rows = []
    for name, s in _scenes(args.quick):
        occupancy = s.grid.occupied.mean()
        ours_runs, ours_cpu = [], []
        for _ in range(args.repeats):
            c0 = time.process_time()
            plan = plan_pick_and_place(s.grid, s.start, s.grasp, s.place, 49, s.object_voxels, cfg)
            ours_cpu.append(time.process_time() - c0)
            ours_runs.append(plan.timings)
        centre, radius = object_geometry(s.grid, s.object_voxels, s.grasp)
        carry = radius + float(np.linalg.norm(centre - s.grasp)) / s.grid.voxel_size
        ref_runs, ref_cpu = [], []
        for _ in range(args.ref_repeats):
            c0 = time.process_time()
            ref = reference_plan(s.grid, s.start, s.grasp, s.place, 49, s.object_voxels, cfg, carry)
            ref_cpu.append(time.process_time() - c0)
            ref_runs.append(ref["timings"])
        same = all(
            abs(path_length(a) - path_length(b)) <= 1e-6 * max(1.0, path_length(b))
            for a, b in zip(plan.initial_paths, ref["initial_paths"], strict=True)
        )
        gap = max(
            float(np.abs(a - b).max()) / s.grid.voxel_size
            for a, b in zip(plan.optimized_paths, ref["optimized_paths"], strict=True)
        )
        cpu = (statistics.median(ours_cpu) * 1e3, statistics.median(ref_cpu) * 1e3)
        rows.append((name, occupancy, _median(ours_runs), _median(ref_runs), same, gap, plan.adjustments, cpu))

    print()
    print("| scene | stage | md3d (ms) | reference (ms) | speed-up |")
    print("|---|---|---:|---:|---:|")
    for name, occ, ours, ref, *_ in rows:
        for k in STAGES:
            ratio = ref[k] / ours[k] if ours[k] > 0 else float("inf")
            label = f"{name} ({occ:.0%} occupied)" if k == "sdf" else ""
            print(f"| {label} | {k} | {ours[k]:.1f} | {ref[k]:.1f} | {ratio:.1f}x |")
    print()
    for name, _, ours, ref, same, gap, notes, cpu in rows:
        target = TARGETS_MS[name]
        verdict = "meets" if ours["total"] <= target else "MISSES"
        print(f"{name}: total {ours['total']:.1f} ms {verdict} the {target} ms target, "
              f"{ref['total'] / ours['total']:.1f}x the reference (CPU time {cpu[0]:.1f} vs {cpu[1]:.1f} ms); "
              f"A* path lengths equal: {same}; max |optimised - reference| {gap:.2g} voxels"
              + (f"; notes: {notes}" if notes else ""))
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the end (wall times stretch "
          "when other processes share the cores; CPU times less so)")


if __name__ == "__main__":
    main()

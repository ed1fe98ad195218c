"""Perception benchmark: a 518x392 point map -> 64^3 occupancy (filter, extrude, voxelise, plane fit) against
the Open3D Poisson path in the same run; on the synthetic demo scene also the object volume each path recovers.

    .venv/bin/python benchmarks/bench_perception.py [--repeats 9] [--poisson-repeats 3]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from md3d.geometry import scale_intrinsics
from md3d.perception.filtering import filter_pointmap
from md3d.perception.occupancy import GridConfig, occupancy_from_pointmap
from md3d.perception.plane import support_plane
from md3d.perception.pointmap import PointMap

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
W, H = 518, 392


def tum_pointmap() -> PointMap | None:
    """The real TUM desk depth resized (nearest) to 518x392, with scaled intrinsics."""
    from PIL import Image

    from md3d.perception.camera import load_depth

    path = DATA / "rgbd" / "tum" / "TUM_depth.png"
    if not path.is_file():
        return None
    depth = load_depth(path, 5000.0)
    small = np.asarray(Image.fromarray(depth).resize((W, H), Image.NEAREST))
    K = scale_intrinsics([525.0, 525.0, 319.5, 239.5], W / depth.shape[1], H / depth.shape[0])
    return PointMap.from_depth(small, K)


def run_path(pm: PointMap, cfg: GridConfig) -> tuple[dict[str, float], np.ndarray]:
    """One default-path pass, timed by stage; returns the timings (s) and the occupied grid."""
    # densify=column needs the table; found outside the timed stages (the plane fit is timed below)
    plane = support_plane(pm, filter_pointmap(pm, cfg.edge_threshold), cfg)[0] if cfg.densify == "column" else None
    t = [time.perf_counter()]
    valid = filter_pointmap(pm, cfg.edge_threshold, cfg.min_confidence)
    t.append(time.perf_counter())
    occ = occupancy_from_pointmap(pm, valid, cfg, plane=plane)
    t.append(time.perf_counter())
    support_plane(pm, valid, cfg)  # the support, the planes parallel to it and the walls
    t.append(time.perf_counter())
    d = np.diff(t)
    return {"filter": d[0], "voxelise+densify+unknown": d[1], "plane fit": d[2], "total": float(d.sum())}, occ.occupied


def median_times(fn: Callable[[], dict[str, float]], repeats: int) -> dict[str, float]:
    """Median of each timing over `repeats` runs after one warm-up run."""
    fn()
    runs = [fn() for _ in range(repeats)]
    return {k: float(np.median([r[k] for r in runs])) for k in runs[0]}


def main() -> None:
    """Print the timing table (and the volume table on the synthetic scene)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--poisson-repeats", type=int, default=3)
    args = ap.parse_args()

    scenes: list[tuple[str, PointMap, GridConfig, np.ndarray | None]] = []
    pm = tum_pointmap()
    if pm is not None:
        scenes.append(("TUM desk (real Kinect)", pm, GridConfig.shipped(fit="scene"), None))
    try:
        from md3d.data.synthetic.world import demo_scene

        demo = demo_scene(image_size=(H, W))
        lo, hi = demo.occupancy.bounds
        scenes.append(("synthetic demo", PointMap.from_depth(demo.depth, demo.K),
                       GridConfig.shipped(bounds=[lo.tolist(), hi.tolist()]), np.asarray(demo.object_voxels, bool)))
    except ImportError:
        pass
    if not scenes:
        raise SystemExit("no input: neither the TUM RGB-D desk frame nor md3d.data.synthetic.world is available")

    print(f"Point map {W}x{H} -> 64^3 occupancy, median of {args.repeats} runs "
          f"({args.poisson_repeats} for Poisson)\n")
    print("| scene | path | filter ms | voxelise+densify+unknown ms | plane fit ms | total ms | vs default |")
    print("|---|---|---:|---:|---:|---:|---:|")
    volumes = []
    for name, pm, base, obj_truth in scenes:
        rows = [("extrude k=4 (default)", base, args.repeats)]
        rows += [(f"extrude k={k}", GridConfig(**{**base.__dict__, "extrude": k}), args.repeats) for k in (0, 3, 6)]
        rows.append(("column (solid down to the table)", GridConfig(**{**base.__dict__, "densify": "column"}),
                     args.repeats))
        rows.append(("Poisson (Open3D, depth 8)", GridConfig(**{**base.__dict__, "densify": "poisson"}),
                     args.poisson_repeats))
        default_total = None
        for label, cfg, n in rows:
            tm = median_times(lambda pm=pm, cfg=cfg: run_path(pm, cfg)[0], n)
            default_total = default_total or tm["total"]
            ms = {k: 1000 * v for k, v in tm.items()}
            print(f"| {name} | {label} | {ms['filter']:.1f} | {ms['voxelise+densify+unknown']:.1f} | "
                  f"{ms['plane fit']:.1f} | {ms['total']:.1f} | {tm['total'] / default_total:.2f}x |")
            if obj_truth is not None:
                occupied = run_path(pm, cfg)[1]
                volumes.append((label, (occupied & obj_truth).sum() / max(obj_truth.sum(), 1)))
    if volumes:
        print("\nSynthetic demo: fraction of the picked object's exact voxels that are occupied\n")
        print("| path | object volume recovered |")
        print("|---|---:|")
        for label, frac in volumes:
            print(f"| {label} | {100 * frac:.0f}% |")


if __name__ == "__main__":
    main()

"""Segmentation benchmark on cluttered synthetic tables with exact instance ids (md3d.perception.benchmark_scenes):
per-object mask IoU and centre error, old perception vs new, and per-stage timings at 1280x720 on one thread.

    python benchmarks/bench_segmentation.py [--seeds 0 1] [--heldout 2 3 4 5] [--size 720 1280] [--repeats 5]
                                            [--exact-depth] [--holes]
    python benchmarks/bench_segmentation.py --real DIR [--dev-frames NAME ...] [--sam-dir DIR] [--overlays OUT]
                                            [--void-band PX] [--real-timing [--size H W] [--repeats N]]

Scene seeds are split: `--seeds` (0, 1) are the development set the segmenter was tuned on, `--heldout`
(2..5) were never looked at while changing code; both sets are reported, the held-out one is the number.

Rows, all in this run on the same scenes and clicks (a click at each object's most interior visible pixel):
  old        the previous default: RANSAC plane picked by up_hint, height-only geometric segmenter, a box
             as deep as it is wide, the grid over the whole scene
  geometric  the old segmenter on the new plane, amodal box and workspace grid
  convexity  the new default: depth-jump + concave-fold label map
  box-centre the same masks, the centre that of the visible footprint's box (grid.half_turn=false): the
             baseline of the half-turn completion of hidden backs
  +colour    the new segmenter with the optional colour-edge cue
  true-mask  each object's exact visible mask through the same completion (plane, amodal box): the error
             left when segmentation is perfect (not a method; it shows what the completion costs)
Depth is sensor-like (blurred across edges, noise ~ z^2, mm steps) unless --exact-depth; --holes adds a
structured-light sensor's missing pixels (grazing surfaces, projector shadows, speckles). Goal (issue 13):
IoU >= 0.8 and centre error <= 1.5 cm for >= 90% of objects.

With --real DIR the benchmark runs on real labelled RGB-D frames instead (md3d.perception.benchmark_real:
each sub-folder holds color.png, depth.npy, K.json, labels.png, optionally gt.json centres): per object the
one-click IoU, whether the mask takes most of another object (a merge), the centre error where gt.json has
one, and the time per frame, in rows per source and per frame split (`--dev-frames`: the frames changes
were judged on; the rest are held out); then the interactive protocol of click-based segmentation (next
click at the most interior pixel of the largest error region, up to 10 clicks): NoC@85 / NoC@90 (clicks
to reach that IoU, 10 when never) and the share never reached, strict and, beside it, with a void band of
`--void-band` px around each true outline ignored (PASCAL VOC's void border: labels projected from
annotated poses sit a few pixels off the image edges). --real-timing first times a new frame, a click on
another object and a prompt at --size on a synthetic scene rendered at that size (the baseline) and on each
source's first real frame scaled to it. Goals (issue 22): one-click IoU >= 0.8 for
>= 80% of objects, <= 1 merge per 20 objects, NoC@85 <= 2.0, median centre error <= 1.5 cm.
"""

from __future__ import annotations

import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

ELEVATIONS = (30.0, 45.0, 60.0, 75.0, 85.0)
GEOMETRIC = {"_target_": "md3d.perception.segmenters.GeometricSegmenter"}
CONVEXITY = {"_target_": "md3d.perception.segmenters.ConvexitySegmenter"}
COLOUR = {**CONVEXITY, "colour_edge": 40.0}
METHODS = ("old", "geometric", "convexity", "box-centre", "+colour", "true-mask")
REAL_METHODS = ("old", "convexity", "box-centre", "true-mask")
# the row whose centre is the visible footprint's box (no half-turn completion): the baseline of the centres
GRIDS = {"box-centre": {"half_turn": False}}
# Frames of ../shared/data/real_clutter the segmenter was tuned on (whole scenes / sequences, so no near
# duplicate of a development frame is held out); every other frame is held out.
DEV_FRAMES = ("ycbv0001_000001", "ycbv0001_000020", "ycbv0049_000001", "ycbv0049_000020",
              "ocid_20180824-132610", "ocid_20180824-132633", "ocid_20180824-135326", "ocid_20180824-135533")
MAX_CLICKS = 10


def legacy_box_centre(points: np.ndarray, plane) -> np.ndarray:  # noqa: ANN001 - md3d Plane
    """The previous object centre: visible extent across the view, depth along it assumed >= that width."""
    up = plane.normal
    view = points.mean(axis=0)
    view = view - (view @ up) * up
    if np.linalg.norm(view) < 1e-9:
        view = np.cross(up, [1.0, 0.0, 0.0])
    along = view / np.linalg.norm(view)
    across = np.cross(up, along)
    a, b, c = points @ across, points @ along, plane.distance(points)
    lo_a, hi_a = np.percentile(a, [2, 98])
    lo_b, hi_b = np.percentile(b, [2, 98])
    top = max(float(np.percentile(c, 98)), 1e-6)
    hi_b = max(hi_b, lo_b + (hi_a - lo_a))
    foot = plane.project(np.zeros(3))
    return (foot + ((lo_a + hi_a) / 2 - foot @ across) * across + ((lo_b + hi_b) / 2 - foot @ along) * along
            + (top / 2) * up)


def legacy(scene, click):  # noqa: ANN001, ANN201 - (mask, centre)
    """The previous default pipeline's mask and object centre for one click."""
    from md3d.errors import PerceptionError
    from md3d.perception.filtering import filter_pointmap
    from md3d.perception.occupancy import GridConfig, scene_frame
    from md3d.perception.plane import choose_support_plane, fit_planes
    from md3d.perception.pointmap import PointMap
    from md3d.perception.segmenters import GeometricSegmenter

    pm = PointMap.from_depth(scene.depth, scene.K)
    cfg = GridConfig.shipped(fit="scene")
    valid = filter_pointmap(pm, cfg.edge_threshold)
    _, vs = scene_frame(pm, valid, cfg)
    idx = np.flatnonzero(valid)
    idx = idx[:: max(1, len(idx) // 4000)]
    planes = fit_planes(pm.points.reshape(-1, 3)[idx], 0.5 * vs, 3, 500)
    u, v = click
    plane = choose_support_plane(planes, np.array([0.0, -1.0, 0.0]), 60.0, pm.points[v, u].astype(np.float64),
                                 0.5 * vs)
    mask = GeometricSegmenter()(scene.rgb, click, pointmap=pm, valid=valid, plane=plane, voxel_size=vs,
                                planes=planes)
    on = mask & valid & (plane.distance(pm.points) > 0.5 * vs)
    if not on.any():
        raise PerceptionError("old: nothing above the plane in the mask")
    return mask, legacy_box_centre(pm.points[on].astype(np.float64), plane)


class TruthMask:
    """A segmenter that returns a fixed mask (an object's exact visible pixels), for the `true-mask` row."""

    def __init__(self, mask: np.ndarray) -> None:
        self.mask = mask

    def __call__(self, image: np.ndarray, click: tuple[float, float], **_: object) -> np.ndarray:
        """The fixed mask, whatever the click."""
        return self.mask


def evaluate(scene, method: str):  # noqa: ANN001, ANN201 - list of (layout, iou, centre error m)
    """IoU and centre error of every object of `scene` with `method` (old | geometric | convexity | +colour |
    true-mask)."""
    from md3d.errors import InputError, PerceptionError
    from md3d.perception import perceive

    source = {"_target_": "md3d.perception.sources.SyntheticSource", "depth": scene.depth, "K": scene.K}
    seg = {"geometric": GEOMETRIC, "convexity": CONVEXITY, "+colour": COLOUR}.get(method, CONVEXITY)
    rows = []
    for obj in scene.objects:
        truth = scene.instance == obj.instance_id
        try:
            if method == "old":
                mask, centre = legacy(scene, obj.click)
            else:
                est = perceive(scene.rgb, source, {"object": obj.click, "target": scene.table_click,
                                                   "gripper": scene.table_click, "gripper_height": 0.2},
                               GRIDS.get(method), segmenter_cfg=TruthMask(truth) if method == "true-mask" else seg)
                mask, centre = est.object_mask, est.object_centre
        except (PerceptionError, InputError):  # e.g. the click on a hole of the depth (--holes): a miss
            rows.append((obj.layout, 0.0, np.inf))
            continue
        iou = float((mask & truth).sum() / max((mask | truth).sum(), 1))
        rows.append((obj.layout, iou, float(np.linalg.norm(centre - obj.centre))))
    return rows


def summary(rows) -> str:  # noqa: ANN001
    """Table cells: objects, median IoU, median centre error (cm), share meeting IoU >= 0.8 and <= 1.5 cm."""
    iou = np.array([r[1] for r in rows])
    err = np.array([r[2] for r in rows])
    good = (iou >= 0.8) & (err <= 0.015)
    med_err = float(np.median(err))
    return (f"{len(rows)} | {np.median(iou):.3f} | {100 * med_err:.2f} | {100 * (iou >= 0.8).mean():.0f}% | "
            f"{100 * (err <= 0.015).mean():.0f}% | {100 * good.mean():.1f}% ({int(good.sum())}/{len(rows)})")


def stage_times(scene, repeats: int) -> dict[str, float]:  # noqa: ANN001
    """Median seconds of each perception stage on one frame, label-map cache cleared before every run."""
    from md3d.perception.filtering import filter_pointmap
    from md3d.perception.objects import object_box
    from md3d.perception.occupancy import (
        GridConfig,
        complete_to_plane,
        occupancy_from_pointmap,
        workspace_frame,
    )
    from md3d.perception.plane import support_plane
    from md3d.perception.pointmap import PointMap
    from md3d.perception.segmenters import ConvexitySegmenter
    from md3d.perception.segmenters.convexity import background_planes
    from md3d.perception.surface import clear_cache

    pm = PointMap.from_depth(scene.depth, scene.K)
    cfg = GridConfig.shipped()
    col = GridConfig.shipped(densify="column")
    obj = scene.objects[0]
    u, v = obj.click
    runs = []
    for _ in range(repeats + 1):
        clear_cache()
        t = {}
        t0 = time.perf_counter()
        valid = filter_pointmap(pm, cfg.edge_threshold)
        t["filter"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        plane, planes = support_plane(pm, valid, cfg, above=pm.points[v, u].astype(np.float64), click=obj.click)
        t["normals + plane"] = time.perf_counter() - t0
        seg = ConvexitySegmenter()
        t0 = time.perf_counter()
        seg.label_map(scene.rgb, pm, valid, plane, background_planes(plane, planes))
        t["label map"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        mask = seg(scene.rgb, obj.click, pointmap=pm, valid=valid, plane=plane, planes=planes)
        t["2nd click (cached)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        pts = pm.points[mask & pm.valid].astype(np.float64)
        box = object_box(pts, plane)
        t["completion (box)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        frame = workspace_frame(np.concatenate([box.corners(), pm.points[v, u][None]]), plane, box.radius, cfg)
        occupancy_from_pointmap(pm, valid, cfg, frame, plane)
        complete_to_plane(pts, plane, frame[0], frame[1], cfg.shape)
        t["voxelise (extrude)"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        occupancy_from_pointmap(pm, valid, col, frame, plane)
        t["voxelise (column)"] = time.perf_counter() - t0
        runs.append(t)
    runs = runs[1:]  # the first run compiles / loads numba's cache
    return {k: float(np.median([r[k] for r in runs])) for k in runs[0]}


def occupancy_quality(scene, densify: str) -> tuple[float, float]:  # noqa: ANN001
    """Recall of the solid space above the table (objects, robot) in the workspace grid of the first
    object's click, and precision: occupied voxels above the table within one voxel of a solid."""
    from scipy.ndimage import binary_dilation

    from md3d.perception import perceive

    obj = scene.objects[0]
    source = {"_target_": "md3d.perception.sources.SyntheticSource", "depth": scene.depth, "K": scene.K}
    est = perceive(scene.rgb, source, {"object": obj.click, "target": scene.table_click,
                                       "gripper": scene.table_click, "gripper_height": 0.2}, {"densify": densify})
    grid = est.grid
    idx = np.argwhere(np.ones(grid.occupied.shape, dtype=bool))
    centres = grid.origin + (idx + 0.5) * grid.voxel_size
    truth = scene.solid(centres).reshape(grid.occupied.shape)
    above = (est.plane.distance(centres) > grid.voxel_size).reshape(grid.occupied.shape)
    pred = grid.occupied & above
    recall = float((pred & truth).sum() / max((truth & above).sum(), 1))
    precision = float((pred & binary_dilation(truth)).sum() / max(pred.sum(), 1))
    return recall, precision


def accuracy_tables(results: dict) -> None:
    """Print the per-elevation and per-layout tables of the accuracy rows."""
    print("\nPer elevation (objects meeting both goals):\n")
    print("| method | " + " | ".join(f"{e:g} deg" for e in ELEVATIONS) + " |")
    print("|---|" + "---:|" * len(ELEVATIONS))
    for method, per_scene in results.items():
        cells = []
        for el in ELEVATIONS:
            rs = [r for sc, rr in per_scene if sc.elevation_deg == el for r in rr]
            ok = [(r[1] >= 0.8) & (r[2] <= 0.015) for r in rs]
            cells.append(f"{100 * np.mean(ok):.0f}%")
        print(f"| {method} | " + " | ".join(cells) + " |", flush=True)

    layouts = sorted({r[0] for per in results.values() for _, rr in per for r in rr})
    print("\nPer layout (median IoU / median centre error cm / both goals):\n")
    print("| method | " + " | ".join(layouts) + " |")
    print("|---|" + "---:|" * len(layouts))
    for method, per_scene in results.items():
        cells = []
        for lay in layouts:
            rs = [r for _, rr in per_scene for r in rr if r[0] == lay]
            iou = np.array([r[1] for r in rs])
            err = np.array([r[2] for r in rs])
            good = 100 * ((iou >= 0.8) & (err <= 0.015)).mean()
            cells.append(f"{np.median(iou):.2f} / {100 * np.median(err):.1f} / {good:.0f}%")
        print(f"| {method} | " + " | ".join(cells) + " |", flush=True)


def accuracy(scenes: list, methods: list[str]) -> dict:
    """Print the summary row of every method on `scenes`, then the per-elevation and per-layout tables."""
    results = {}
    if methods:
        print("| method | objects | median IoU | median centre err cm | IoU>=0.8 | err<=1.5cm | both |")
        print("|---|---:|---:|---:|---:|---:|---:|", flush=True)
    for method in methods:
        per_scene = [(sc, evaluate(sc, method)) for sc in scenes]
        results[method] = per_scene
        print(f"| {method} | {summary([r for _, rr in per_scene for r in rr])} |", flush=True)
    if results:
        accuracy_tables(results)
    return results


def real_inputs(frame, click):  # noqa: ANN001, ANN201 - (PointMap, valid, support plane, planes)
    """What perceive hands its segmenter for a click on a real frame: point map, filtered pixels, planes."""
    from md3d.perception.filtering import filter_pointmap
    from md3d.perception.objects import surface_point
    from md3d.perception.occupancy import GridConfig
    from md3d.perception.plane import support_plane
    from md3d.perception.pointmap import PointMap

    cfg = GridConfig.shipped()
    pm = PointMap.from_depth(frame.depth, frame.K)
    valid = filter_pointmap(pm, cfg.edge_threshold, cfg.min_confidence)
    plane, planes = support_plane(pm, valid, cfg, above=surface_point(pm.points, valid, click, "object"),
                                  click=click)
    return pm, valid, plane, planes


def real_segmenter(method: str, sam_dir: str | None):  # noqa: ANN201
    """The segmenter config of a real-frame row."""
    if method == "sam":
        return {"_target_": "md3d.perception.segmenters.SamSegmenter", "model_dir": sam_dir}
    return CONVEXITY


def evaluate_real(frame, method: str, sam_dir: str | None = None, void_px: int = 0):  # noqa: ANN001, ANN201
    """Per object of a real frame: (label, IoU, merged labels, centre error m or nan, seconds, mask, IoU with
    a void band of `void_px` px around the true outline left out), one click."""
    from md3d.errors import InputError, PerceptionError
    from md3d.perception import perceive
    from md3d.perception.benchmark_real import iou, merged_into, void_band
    from md3d.perception.surface import clear_cache

    source = {"_target_": "md3d.perception.sources.SyntheticSource", "depth": frame.depth, "K": frame.K}
    clear_cache()  # the first object of a frame pays for its label map
    rows = []
    for obj in frame.objects:
        truth = frame.labels == obj.label
        t0 = time.perf_counter()
        try:
            if method == "old":
                mask, centre = legacy(frame, obj.click)
            else:
                seg = TruthMask(truth) if method == "true-mask" else real_segmenter(method, sam_dir)
                est = perceive(frame.rgb, source, {"object": obj.click, "target": obj.click, "gripper": obj.click,
                                                   "gripper_height": 0.2}, GRIDS.get(method), segmenter_cfg=seg)
                mask, centre = est.object_mask, est.object_centre
        except (PerceptionError, InputError):
            mask, centre = np.zeros_like(truth), None
        dt = time.perf_counter() - t0
        err = np.nan if obj.centre is None else (np.inf if centre is None else
                                                 float(np.linalg.norm(centre - obj.centre)))
        rows.append((obj.label, iou(mask, truth), merged_into(mask, frame.labels, obj.label), err, dt, mask,
                     iou(mask, truth, void_band(truth, void_px))))
    return rows


def interactive_real(frame, method: str, sam_dir: str | None = None, void_px: int = 0):  # noqa: ANN001, ANN201
    """Per object of a real frame, for the strict protocol and (with `void_px`) its void-band variant: the IoU
    after each of up to MAX_CLICKS protocol clicks and the seconds of every click after the first (the label
    map cached)."""
    from md3d.errors import InputError
    from md3d.perception.benchmark_real import void_band
    from md3d.perception.pointmap import build
    from md3d.perception.surface import clear_cache

    seg = build(real_segmenter(method, sam_dir), "segmenter")
    clear_cache()
    out = []
    for obj in frame.objects:
        truth = frame.labels == obj.label
        voids = {"strict": None} | ({f"void {void_px} px": void_band(truth, void_px)} if void_px else {})
        try:
            inputs = real_inputs(frame, obj.click)
        except InputError:  # no depth under the first click
            out.append({k: ([0.0] * MAX_CLICKS, []) for k in voids})
            continue
        out.append({k: click_protocol(seg, frame, obj.click, inputs, truth, void) for k, void in voids.items()})
    return out


def click_protocol(seg, frame, click, inputs, truth, void):  # noqa: ANN001, ANN201 - (IoUs, seconds)
    """The protocol for one object: IoU (outside `void`) after each click, seconds of each further click."""
    from md3d.errors import PerceptionError
    from md3d.perception.benchmark_real import iou, next_click

    pm, valid, plane, planes = inputs
    points: list[tuple[int, int, int]] = []
    mask = np.zeros_like(truth)
    ious, times = [], []
    for k in range(MAX_CLICKS):
        if k:
            nxt = next_click(mask, truth, void)
            if nxt is None:
                ious += [ious[-1]] * (MAX_CLICKS - k)
                break
            points.append(nxt)
        t0 = time.perf_counter()
        try:
            mask = np.asarray(seg(frame.rgb, click, pointmap=pm, valid=valid, plane=plane, voxel_size=None,
                                  planes=planes, points=points or None), dtype=bool)
        except PerceptionError:
            mask = np.zeros_like(truth)
        if k:
            times.append(time.perf_counter() - t0)
        ious.append(iou(mask, truth, void))
    return ious, times


def _real_cells(rows) -> str:  # noqa: ANN001
    """Table cells of one-click rows: objects, median IoU, IoU >= 0.8 (strict, void band), merges, centre
    error."""
    ious = np.array([r[1] for r in rows])
    void = np.array([r[6] for r in rows])
    merges = sum(len(r[2]) > 0 for r in rows)
    errs = np.array([r[3] for r in rows if not np.isnan(r[3])])
    centre = (f"{100 * np.median(errs):.2f} | {100 * (errs <= 0.015).mean():.0f}%" if len(errs) else "- | -")
    return (f"{len(rows)} | {np.median(ious):.3f} | {100 * (ious >= 0.8).mean():.0f}% "
            f"({int((ious >= 0.8).sum())}) | {100 * (void >= 0.8).mean():.0f}% | {merges} | {centre}")


def real_benchmark(root: str, methods: list[str], dev: set[str], sam_dir: str | None, overlays: str | None,
                   verbose: bool, only: set[str] | None = None, void_px: int = 5,
                   timing: tuple[tuple[int, int], int] | None = None) -> None:
    """Print the one-click and interactive tables on the real frames under `root`."""
    from md3d.perception.benchmark_real import load_frames

    frames = [f for f in load_frames(root) if not only or f.name in only]
    groups = {}
    for f in frames:
        groups.setdefault(f.source, []).append(f.name)
    groups["development"] = [f.name for f in frames if f.name in dev]
    groups["held-out"] = [f.name for f in frames if f.name not in dev]
    groups["all"] = [f.name for f in frames]
    groups = {g: set(names) for g, names in groups.items() if names}
    if timing:
        timing_table(frames, *timing)
    n_obj = sum(len(f.objects) for f in frames)
    print(f"\n## real frames: {len(frames)} frames, {n_obj} objects ({root}), one click at each object's most "
          "interior pixel\n")
    print(f"| method | frames | objects | median IoU | IoU>=0.8 | IoU>=0.8 void {void_px} px | merges | "
          "median centre err cm | err<=1.5cm | ms first click | ms later click |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|", flush=True)
    for method in methods:
        per = {f.name: evaluate_real(f, method, sam_dir, void_px) for f in frames}
        if verbose:
            for f in frames:
                for obj, r in zip(f.objects, per[f.name], strict=True):
                    print(f"  {method} {f.name} #{obj.label} click {obj.click} IoU {r[1]:.2f} merged {r[2]} "
                          f"centre {100 * r[3]:.1f} cm", flush=True)
        if overlays:
            save_overlays(frames, per, method, overlays)
        for g, names in groups.items():
            rows = [r for n in sorted(names) for r in per[n]]
            first = [per[n][0][4] for n in names if per[n]]
            later = [r[4] for n in names for r in per[n][1:]]
            print(f"| {method} | {g} | {_real_cells(rows)} | {1000 * np.median(first):.0f} | "
                  f"{1000 * np.median(later) if later else float('nan'):.0f} |", flush=True)

    inter = [m for m in ("convexity", "sam") if m in methods]
    if not inter:
        return
    print(f"\nInteractive protocol (next click at the most interior pixel of the largest error region, up to "
          f"{MAX_CLICKS} clicks):\n")
    print("| method | frames | objects | NoC@85 | NoC@90 | never 85 | never 90 | mIoU 1 click | mIoU 3 clicks | "
          "mIoU 5 clicks | ms further click |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|", flush=True)
    for method in inter:
        per = {f.name: interactive_real(f, method, sam_dir, void_px) for f in frames}
        if verbose:
            for f in frames:
                for obj, r in zip(f.objects, per[f.name], strict=True):
                    for variant, (ious, _) in r.items():
                        print(f"  {method} {variant} {f.name} #{obj.label} " + " ".join(f"{x:.2f}" for x in ious),
                              flush=True)
        for variant in next(iter(per.values()))[0]:
            name = method if variant == "strict" else f"{method} ({variant})"
            for g, names in groups.items():
                runs = [r[variant] for n in sorted(names) for r in per[n]]
                print(f"| {name} | {g} | {_protocol_cells(runs)} |", flush=True)


def _protocol_cells(runs) -> str:  # noqa: ANN001
    """Table cells of the protocol: objects, NoC@85/90, never reached, mIoU after 1/3/5 clicks, ms per click."""
    from md3d.perception.benchmark_real import clicks_to_reach

    curves = np.array([r[0] for r in runs])
    times = [t for r in runs for t in r[1]]
    n85 = [clicks_to_reach(list(c), 0.85, MAX_CLICKS) for c in curves]
    n90 = [clicks_to_reach(list(c), 0.90, MAX_CLICKS) for c in curves]
    never85 = np.mean([c.max() < 0.85 for c in curves])
    never90 = np.mean([c.max() < 0.90 for c in curves])
    return (f"{len(runs)} | {np.mean(n85):.2f} | {np.mean(n90):.2f} | {100 * never85:.0f}% | {100 * never90:.0f}% | "
            f"{curves[:, 0].mean():.3f} | {curves[:, 2].mean():.3f} | {curves[:, 4].mean():.3f} | "
            f"{1000 * np.median(times) if times else float('nan'):.0f}")


def click_times(frame, repeats: int) -> dict[str, float]:  # noqa: ANN001
    """Median seconds, cache cleared before each run, of a new frame's first click (filter, normals, plane,
    label map, mask), a click on another object of it and a correcting prompt (a negative point in the mask)."""
    from md3d.perception.segmenters import ConvexitySegmenter
    from md3d.perception.surface import clear_cache

    first, other = sorted(frame.objects, key=lambda o: -o.pixels)[:2]
    seg = ConvexitySegmenter()
    runs = []
    for _ in range(repeats + 1):
        clear_cache()
        t0 = time.perf_counter()
        pm, valid, plane, planes = real_inputs(frame, first.click)
        mask = seg(frame.rgb, first.click, pointmap=pm, valid=valid, plane=plane, planes=planes)
        t1 = time.perf_counter()
        seg(frame.rgb, other.click, pointmap=pm, valid=valid, plane=plane, planes=planes)
        t2 = time.perf_counter()
        vv, uu = np.nonzero(mask)
        prompt = [(int(uu[len(uu) // 2]), int(vv[len(vv) // 2]), 0)]
        seg(frame.rgb, first.click, pointmap=pm, valid=valid, plane=plane, planes=planes, points=prompt)
        runs.append({"new frame": t1 - t0, "another object": t2 - t1, "a prompt": time.perf_counter() - t2})
    runs = runs[1:]  # the first run compiles / loads numba's cache
    return {k: float(np.median([r[k] for r in runs])) for k in runs[0]}


def timing_table(frames, size: tuple[int, int], repeats: int) -> None:  # noqa: ANN001
    """Click times at `size` on a synthetic scene rendered at that size (the baseline) and on each source's
    first frame scaled to it."""
    from md3d.perception.benchmark_real import RealFrame, RealObject, upscaled
    from md3d.perception.benchmark_scenes import cluttered_scene

    sc = cluttered_scene(2, 45.0, size, sensor=True)
    labels = np.zeros(sc.instance.shape, np.int32)
    for k, obj in enumerate(sc.objects, start=1):
        labels[sc.instance == obj.instance_id] = k
    objs = [RealObject(k, obj.click, int((labels == k).sum())) for k, obj in enumerate(sc.objects, start=1)]
    rows = [("synthetic seed 2, 45 deg (baseline)", RealFrame("synthetic", "synthetic", sc.rgb, sc.depth, sc.K,
                                                                labels, objs))]
    seen = set()
    for f in frames:
        if f.source not in seen and len(f.objects) >= 2:
            seen.add(f.source)
            rows.append((f"{f.name} (scaled)", upscaled(f, size)))
    print(f"\nClick times at {size[1]}x{size[0]}, one thread, median of {repeats} (cache cleared each run):\n")
    print("| frame | new frame ms | another object ms | a prompt ms | new frame / baseline |")
    print("|---|---:|---:|---:|---:|", flush=True)
    base = None
    for name, frame in rows:
        t = click_times(frame, repeats)
        base = base or t["new frame"]
        print(f"| {name} | {1000 * t['new frame']:.0f} | {1000 * t['another object']:.0f} | "
              f"{1000 * t['a prompt']:.0f} | {t['new frame'] / base:.2f}x |", flush=True)


def save_overlays(frames, per, method: str, out: str) -> None:  # noqa: ANN001
    """One PNG per frame and method: every object's one-click mask outlined (green: IoU >= 0.8, red: not)
    over the image, the true outlines in white and the clicks marked."""
    from scipy.ndimage import binary_erosion

    from md3d.io import write_image

    Path(out).mkdir(parents=True, exist_ok=True)
    for f in frames:
        img = f.rgb.copy()
        for obj, r in zip(f.objects, per[f.name], strict=True):
            truth = f.labels == obj.label
            img[truth & ~binary_erosion(truth)] = (255, 255, 255)
            mask = r[5]
            colour = (0, 220, 0) if r[1] >= 0.8 else (255, 0, 0)
            edge = mask & ~binary_erosion(mask, iterations=2)
            img[edge] = colour
            img[mask & ~edge] = (0.6 * img[mask & ~edge] + 0.4 * np.array(colour)).astype(np.uint8)
            u, v = obj.click
            img[max(v - 2, 0):v + 3, max(u - 2, 0):u + 3] = (255, 255, 0)
        write_image(Path(out) / f"{f.name}_{method}.png", img)


def main() -> None:
    """Print the accuracy tables (per method, per elevation, per layout) on the development and held-out
    seeds, occupancy quality and stage timings."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1], help="development scene seeds")
    ap.add_argument("--heldout", type=int, nargs="*", default=[2, 3, 4, 5],
                    help="held-out scene seeds (never used for tuning; the reported number)")
    ap.add_argument("--size", type=int, nargs=2, default=(720, 1280), metavar=("H", "W"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--exact-depth", action="store_true")
    ap.add_argument("--holes", action="store_true", help="missing depth at grazing surfaces, shadows, speckles")
    ap.add_argument("--methods", nargs="*", default=list(METHODS),
                    help="accuracy rows to run (none: only the occupancy and timing tables)")
    ap.add_argument("--real", metavar="DIR", help="real labelled frames (see the module text) instead of synthetic")
    ap.add_argument("--dev-frames", nargs="*", default=list(DEV_FRAMES),
                    help="--real: names of the development frames (the rest are held out)")
    ap.add_argument("--sam-dir", help="--real: also a `sam` row, SAM loaded from this folder")
    ap.add_argument("--overlays", metavar="OUT", help="--real: write one overlay PNG per frame and method here")
    ap.add_argument("--verbose", action="store_true", help="--real: one line per object")
    ap.add_argument("--frames", nargs="*", help="--real: only these frames (by folder name)")
    ap.add_argument("--real-timing", action="store_true",
                    help="--real: first the click times at --size on a synthetic scene and on each source's first "
                         "frame scaled to it")
    ap.add_argument("--void-band", type=int, default=5, metavar="PX",
                    help="--real: also the protocol with a band of PX px around each true outline ignored "
                         "(PASCAL VOC's void border; 0 = strict only)")
    args = ap.parse_args()
    from md3d.perception.benchmark_scenes import cluttered_scene

    if args.real:
        from md3d.errors import InputError

        methods = [m for m in args.methods if m in REAL_METHODS] if args.methods != list(METHODS) else \
            list(REAL_METHODS)
        if args.sam_dir:
            methods.append("sam")
        try:
            real_benchmark(args.real, methods, set(args.dev_frames), args.sam_dir, args.overlays, args.verbose,
                           set(args.frames or ()), max(args.void_band, 0),
                           (tuple(args.size), args.repeats) if args.real_timing else None)
        except InputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
        return

    unknown = sorted(set(args.methods) - set(METHODS))
    if unknown:
        print(f"error: --methods: unknown {unknown}; choose from {list(METHODS)}", file=sys.stderr)
        raise SystemExit(2)
    if set(args.seeds) & set(args.heldout):
        print(f"error: --seeds and --heldout share seeds {sorted(set(args.seeds) & set(args.heldout))}",
              file=sys.stderr)
        raise SystemExit(2)
    size = tuple(args.size)
    kind = ("exact" if args.exact_depth else "sensor-like") + (" depth with holes" if args.holes else " depth")
    sets = [("development", args.seeds), ("held-out", args.heldout)]
    scenes = {}
    for title, seeds in sets:
        if not seeds:
            continue
        print(f"\n## {title} seeds {seeds}: cluttered synthetic tables at {size[1]}x{size[0]}, elevations "
              f"{list(ELEVATIONS)}, {kind}\n", flush=True)
        scenes[title] = [cluttered_scene(s, el, size, sensor=not args.exact_depth, holes=args.holes)
                         for s in seeds for el in ELEVATIONS]
        accuracy(scenes[title], args.methods)
    if not scenes:
        print("error: no seeds to run (--seeds and --heldout both empty)", file=sys.stderr)
        raise SystemExit(2)
    every = [sc for group in scenes.values() for sc in group]

    print("\nOccupancy above the table vs the exact solids (workspace grid of each scene's first object):\n")
    print("| densify | recall of solid voxels | precision (within 1 voxel) |")
    print("|---|---:|---:|", flush=True)
    for densify in ("extrude", "column"):
        q = np.array([occupancy_quality(sc, densify) for sc in every])
        print(f"| {densify} | {100 * np.median(q[:, 0]):.0f}% | {100 * np.median(q[:, 1]):.0f}% |", flush=True)

    print(f"\nPer-stage time at {size[1]}x{size[0]}, one thread, median of {args.repeats} (cache cleared each run):\n")
    print("| stage | " + " | ".join(f"{e:g} deg" for e in ELEVATIONS) + " |")
    print("|---|" + "---:|" * len(ELEVATIONS), flush=True)
    times = [stage_times(sc, args.repeats) for sc in every[: len(ELEVATIONS)]]
    for stage in times[0]:
        print(f"| {stage} | " + " | ".join(f"{1000 * t[stage]:.0f} ms" for t in times) + " |", flush=True)


if __name__ == "__main__":
    main()

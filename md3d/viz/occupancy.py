"""Perception figures: the object mask and clicks over the image, and a view of the occupancy grid."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from md3d.viz.table import TableFrame

CLICK_COLORS = {
    "object": (64, 160, 255),
    "target": (80, 220, 80),
    "gripper": (255, 64, 64),
    "grasp": (250, 200, 40),
}


def render_overlay(image: np.ndarray, mask: np.ndarray, clicks: object) -> np.ndarray:
    """The image with the object mask tinted and outlined and the clicks (object, target, gripper, grasp)
    marked, the strokes sized with the image."""
    from md3d.viz.overlay import draw_points, outline_mask, overlay_masks

    tinted = overlay_masks(image, mask.astype(bool), colors=(CLICK_COLORS["object"],))[0]
    tinted = outline_mask(tinted, mask, CLICK_COLORS["object"])
    pts = {k: getattr(clicks, k, None) for k in CLICK_COLORS} if not isinstance(clicks, Mapping) else dict(clicks)
    return draw_points(tinted, {k: v for k, v in pts.items() if v is not None}, CLICK_COLORS)


def render_occupancy(
    occupied: np.ndarray,
    origin: np.ndarray,
    voxel_size: float,
    object_voxels: np.ndarray | None = None,
    unknown: np.ndarray | None = None,
    markers: Mapping[str, Sequence[float]] | None = None,
    up: Sequence[float] = (0.0, -1.0, 0.0),
    max_points: int = 12000,
    seed: int = 0,
    frame: TableFrame | None = None,
) -> np.ndarray:
    """A PNG-ready uint8 figure: 3D scatter of occupied voxels (object highlighted, markers for the 3D points)
    beside a top-down view with occupied / object / unknown columns, both in the table's `frame`
    (md3d.viz.table; default: the frame with `up` as normal through the camera's origin)."""
    import matplotlib

    from md3d.viz.table import AXIS_LABELS, TableFrame

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    occ = np.asarray(occupied, dtype=bool)
    obj = np.zeros_like(occ) if object_voxels is None else np.asarray(object_voxels, dtype=bool)
    unk = np.zeros_like(occ) if unknown is None else np.asarray(unknown, dtype=bool)
    centres = lambda m: origin + (np.argwhere(m) + 0.5) * voxel_size  # noqa: E731
    rng = np.random.default_rng(seed)
    scene_pts = centres(occ & ~obj)
    if len(scene_pts) > max_points:
        scene_pts = scene_pts[rng.choice(len(scene_pts), max_points, replace=False)]
    obj_pts = centres(obj)

    # Plot in the table's right-handed frame (right, forward, height), so the scene is upright and the
    # image's right is the plot's right whatever the camera's tilt.
    table = frame or TableFrame.from_plane(up)
    to_table = table.to_table

    fig = plt.figure(figsize=(11, 5), dpi=100)
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    if len(scene_pts):
        p = to_table(scene_pts)
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=1.5, c=p[:, 2], cmap="viridis", alpha=0.5, linewidths=0)
    if len(obj_pts):
        p = to_table(obj_pts)
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=4, c="tab:red", label="object", linewidths=0)
    for (name, xyz), color in zip((markers or {}).items(), ("tab:blue", "tab:green", "tab:orange", "k"), strict=False):
        p = to_table(xyz)
        ax.scatter([p[0]], [p[1]], [p[2]], s=60, c=color, marker="*", label=name, depthshade=False)
    ax.set_xlabel(AXIS_LABELS[0])
    ax.set_ylabel(AXIS_LABELS[1])
    ax.set_zlabel(AXIS_LABELS[2])
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"occupancy {occ.shape[0]}x{occ.shape[1]}x{occ.shape[2]}, voxel {voxel_size:.3g}")

    # Top-down view in the support plane's frame, coloured by height; unknown space is only counted.
    ax2 = fig.add_subplot(1, 2, 2)
    if len(scene_pts):
        p = to_table(scene_pts)
        p = p[np.argsort(p[:, 2])]  # higher voxels drawn last, as seen from above
        sc = ax2.scatter(p[:, 0], p[:, 1], s=3, c=p[:, 2], cmap="viridis", marker="s", linewidths=0)
        fig.colorbar(sc, ax=ax2, label=AXIS_LABELS[2])
    if len(obj_pts):
        p = to_table(obj_pts)
        ax2.scatter(p[:, 0], p[:, 1], s=5, c="tab:red", marker="s", linewidths=0)
    for (name, xyz), color in zip((markers or {}).items(), ("tab:blue", "tab:green", "tab:orange", "k"), strict=False):
        p = to_table(xyz)
        ax2.scatter([p[0]], [p[1]], s=220, c=color, marker="*", label=name, edgecolors="black", zorder=5)
    ax2.set_aspect("equal")
    ax2.set_xlabel(AXIS_LABELS[0])
    ax2.set_ylabel(AXIS_LABELS[1])
    ax2.set_title(f"top view; {int(occ.sum())} occupied, {int(unk.sum())} unknown voxels")
    fig.tight_layout()
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return img


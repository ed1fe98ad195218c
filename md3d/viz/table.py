"""The table's frame for 3D views: up is the support plane's normal, the origin is on the table.

Axes, in camera coordinates: `right` is the camera's x laid onto the table, `forward` = up x right (away
from the camera for a tilted view, towards the image's top for a top-down one), `up` the plane normal
pointing to the camera's side. So the view's right is the image's right whatever the camera's tilt.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

AXIS_LABELS = ("right (m)", "forward (m)", "height above the table (m)")


@dataclass(frozen=True)
class TableFrame:
    """A right-handed frame on the table: `origin` (3,) and `axes` (3, 3) rows right, forward, up, in camera
    coordinates."""

    origin: np.ndarray
    axes: np.ndarray

    @classmethod
    def from_plane(cls, normal: Any, offset: float | None = None, anchor: Any = None) -> TableFrame:
        """The frame of the plane `normal . p + offset = 0` (the normal's side the camera is on is up), its
        origin the foot of `anchor` (e.g. the object centre) on it; without an offset, at `anchor` itself."""
        up = np.asarray(normal, dtype=np.float64).reshape(3)
        up = up / (np.linalg.norm(up) or 1.0)
        if offset is not None and offset < 0:
            up, offset = -up, -offset
        x = np.array([1.0, 0.0, 0.0])
        right = x - (x @ up) * up
        if np.linalg.norm(right) < 1e-6:  # the camera's x is the normal (a camera rolled 90 degrees)
            y = np.array([0.0, 1.0, 0.0])
            right = y - (y @ up) * up
        right /= np.linalg.norm(right)
        forward = np.cross(up, right)
        a = np.zeros(3) if anchor is None else np.asarray(anchor, dtype=np.float64).reshape(3)
        origin = a - ((a @ up) + offset) * up if offset is not None else a
        return cls(origin=origin, axes=np.stack([right, forward, up]))

    def to_table(self, xyz: Any) -> np.ndarray:
        """Camera-frame points (..., 3) in the table frame (right, forward, height)."""
        return (np.asarray(xyz, dtype=np.float64) - self.origin) @ self.axes.T

    @property
    def up(self) -> np.ndarray:
        """The plane normal (camera coordinates)."""
        return self.axes[2]


def scene_table_frame(scene: Any) -> TableFrame:
    """The table frame of a perception SceneEstimate: its support plane, origin below the object."""
    plane = scene.plane
    return TableFrame.from_plane(plane.normal, float(plane.offset), scene.object_centre)

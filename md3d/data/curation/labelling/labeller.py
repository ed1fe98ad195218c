"""The curation labeller: runs the seven labelling stages on a BridgeEpisode and returns a schema Episode."""

from __future__ import annotations

import time
from collections import defaultdict
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from md3d.data.curation import filters
from md3d.data.curation.filters import QualityConfig, Rejected
from md3d.data.curation.labelling import events
from md3d.data.curation.labelling.gripper import track_gripper
from md3d.data.curation.labelling.instruction import parse_object_name
from md3d.data.curation.labelling.objects import object_from_mask
from md3d.data.curation.labelling.validation import umeyama
from md3d.data.episodes.schema import Episode, make_key
from md3d.errors import PerceptionError
from md3d.geometry import project
from md3d.tracks import relatively_static_track
from md3d.utils.registry import gripper_radius as shipped_gripper_radius

if TYPE_CHECKING:
    from md3d.data.curation.bridge import BridgeEpisode
    from md3d.data.curation.labelling.pointmaps import ClipGeometry



@dataclass
class LabelStats:
    """Running totals of one curation run: episodes seen, kept, rejected by reason, seconds per stage."""

    seen: int = 0
    kept: int = 0
    rejected: dict[str, int] = field(default_factory=lambda: defaultdict(int))
    seconds: dict[str, float] = field(default_factory=lambda: defaultdict(float))

    def merge(self, other: LabelStats | Mapping[str, Any]) -> None:
        """Add another run's totals (a LabelStats or its as_dict())."""
        d = other.as_dict() if isinstance(other, LabelStats) else other
        self.seen += int(d.get("seen", 0))
        self.kept += int(d.get("kept", 0))
        for k, v in d.get("rejected", {}).items():
            self.rejected[k] += int(v)
        for k, v in d.get("seconds", {}).items():
            self.seconds[k] += float(v)

    def as_dict(self) -> dict[str, Any]:
        """Plain-dict form for JSON."""
        return {"seen": self.seen, "kept": self.kept, "rejected": dict(self.rejected), "seconds": dict(self.seconds)}


class BridgeLabeller:
    """Point maps -> 3D gripper -> grasp/release -> grounded object -> object track -> filters -> validation.

    Each stage is a swappable component (Hydra groups under conf/curate/): `pointmap` (ClipGeometry from an
    episode), `gripper` (finger detector), `grounding` (object box near a hint), `segmenter` (md3d.perception's
    segmenter protocol: click + box + point map -> mask). Rejections raise `Rejected` with a counted reason.
    `gripper_radius` is in metres (None: conf/gripper_radius.yaml's).
    """

    def __init__(self, pointmap: Any, gripper: Any, grounding: Any, segmenter: Any,
                 quality: QualityConfig | Mapping[str, Any] | None = None, gripper_radius: float | None = None,
                 lift_window: int = 2, grid_size: int = 64,
                 nominal_depth: float = 0.75, min_plane_share: float = 0.25) -> None:
        self.pointmap = pointmap
        self.gripper = gripper
        self.grounding = grounding
        self.segmenter = segmenter
        self.quality = quality if isinstance(quality, QualityConfig) else QualityConfig(**dict(quality or {}))
        self.gripper_radius = float(shipped_gripper_radius() if gripper_radius is None else gripper_radius)
        self.lift_window = int(lift_window)
        self.grid_size = int(grid_size)
        self.nominal_depth = float(nominal_depth)
        self.min_plane_share = float(min_plane_share)
        self.stats = LabelStats()

    @contextmanager
    def _timed(self, stage: str, seconds: dict[str, float]) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            seconds[stage] = seconds.get(stage, 0.0) + dt
            self.stats.seconds[stage] += dt

    def estimators(self) -> dict[str, str]:
        """Which component produced each label (recorded in meta.json)."""
        import md3d

        def name(c: Any) -> str:
            return str(getattr(c, "name", type(c).__name__))

        return {"pointmap": name(self.pointmap), "gripper": name(self.gripper), "grounding": name(self.grounding),
                "segmenter": name(self.segmenter), "md3d": md3d.__version__}

    def __call__(self, ep: BridgeEpisode) -> Episode | None:
        """Label `ep`; None when a filter rejects it (counted in `stats.rejected`)."""
        self.stats.seen += 1
        try:
            out = self.label(ep)
        except Rejected as rej:
            self.stats.rejected[rej.reason] += 1
            return None
        self.stats.kept += 1
        return out

    def label(self, ep: BridgeEpisode) -> Episode:
        """Label `ep` or raise Rejected naming the failed filter (with the seconds spent per stage)."""
        seconds: dict[str, float] = {}
        try:
            return self._label(ep, seconds)
        except Rejected as rej:
            rej.seconds = seconds
            raise

    def _label(self, ep: BridgeEpisode, seconds: dict[str, float]) -> Episode:
        q = self.quality
        T = ep.num_steps
        if T < q.min_steps:
            raise Rejected(filters.TOO_SHORT, f"{T} frames (min {q.min_steps})")
        with self._timed("events", seconds):
            opening = None if ep.state is None else ep.state[:, 6]
            grasp, release = events.find_events(ep.gripper_command, opening, T, q.require_release,
                                                q.check_gripper_state, q.min_state_drop)
        with self._timed("pointmap", seconds):
            geometry = self.pointmap(ep)
        with self._timed("gripper", seconds):
            track = track_gripper(self.gripper(ep), geometry, self.lift_window, q.max_gap, q.max_missing_frac,
                                  q.max_jump)
        with self._timed("object", seconds):
            name = parse_object_name(ep.instruction)
            mask, centre, radius = self.ground_object(ep.frames[0], geometry, name, track.xyz[grasp])
            obj = relatively_static_track(centre, track.xyz, grasp, release)
        with self._timed("validation", seconds):
            alignment = None
            if ep.state is not None:
                alignment = umeyama(track.xyz, ep.state[:, :3])
                limit = q.max_alignment_rmse
                if alignment is not None and limit is not None and alignment.rmse > limit:
                    raise Rejected(filters.ALIGNMENT, f"RMSE {alignment.rmse:.4f} > {limit}")
        episode = self._episode(ep, geometry, track, obj, mask, name, radius, grasp, release, alignment)
        episode.meta["label_seconds"] = {k: round(v, 6) for k, v in seconds.items()}
        return episode

    def ground_object(self, image: np.ndarray, geometry: ClipGeometry, name: str,
                      gripper_at_grasp: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """First-frame mask, 3D centre and radius of the object under the gripper's grasp position."""
        from md3d.perception.plane import choose_support_plane, fit_planes
        from md3d.perception.pointmap import PointMap

        (hint,), _ = project(np.asarray(gripper_at_grasp, dtype=np.float64)[None], geometry.K)
        box = self.grounding(image, name, hint)
        if box is None:
            raise Rejected(filters.GROUNDING_FAILED, f"no box for {name!r} near ({hint[0]:.0f}, {hint[1]:.0f})")
        valid = geometry.valid(0)
        points = geometry.points[0]
        pts = points[valid]
        if len(pts) < 3:
            raise Rejected(filters.NO_GEOMETRY, "first frame has fewer than 3 valid points")
        # Segmentation scale from the scene's depth, not its extent (a far wall would coarsen it).
        voxel = geometry.median_depth / self.grid_size
        pm = PointMap(points=points, confidence=geometry.confidence[0], K=geometry.K, metric=geometry.metric)
        try:
            planes = fit_planes(pts, distance=voxel)
            # The support is the nearest sizeable plane below the grasp (a sink floor, a counter, the
            # table); small planes RANSAC finds through clutter would cut objects in half.
            planes = [p for p in planes if p.inliers >= self.min_plane_share * planes[0].inliers]
            plane = choose_support_plane(planes, above=np.asarray(gripper_at_grasp))
            mask = self.segmenter(image, (float(hint[0]), float(hint[1])), pointmap=pm, valid=valid, plane=plane,
                                  voxel_size=voxel, box=tuple(float(b) for b in box))
        except PerceptionError as exc:
            raise Rejected(filters.GROUNDING_FAILED, str(exc)) from None
        mask = np.asarray(mask, dtype=bool)
        if (mask & valid).sum() < self.quality.min_mask_pixels:
            raise Rejected(filters.EMPTY_MASK, f"mask of {name!r} has {int((mask & valid).sum())} valid pixels")
        centre, radius = object_from_mask(points, valid, mask)
        return mask, centre, radius

    def _gripper_radius(self, geometry: ClipGeometry, alignment: Any) -> float:
        """The configured gripper radius (metres) in the track's units."""
        if geometry.metric:
            return self.gripper_radius
        if alignment is not None and alignment.scale > 0:
            return self.gripper_radius / alignment.scale
        return self.gripper_radius * geometry.median_depth / self.nominal_depth

    def _episode(self, ep: BridgeEpisode, geometry: ClipGeometry, track: Any, obj: np.ndarray, mask: np.ndarray,
                 name: str, radius: float, grasp: int, release: int | None, alignment: Any) -> Episode:
        T, (h, w) = ep.num_steps, ep.frames.shape[1:3]
        meta = {
            "instruction": ep.instruction,
            "object_name": name,
            "fps": ep.fps,
            "source": ep.source,
            "grasp_frame": int(grasp),
            "release_frame": int(T if release is None else release),
            "object_radius": float(radius),
            "gripper_radius": float(self._gripper_radius(geometry, alignment)),
            "image_size": [int(h), int(w)],
            "estimators": self.estimators(),
            "metric": bool(geometry.metric),
            "bridge_id": ep.id,
            "gripper_filled_frames": track.num_filled,
            "alignment_rmse": None if alignment is None else float(alignment.rmse),
            "alignment_scale": None if alignment is None else float(alignment.scale),
            "quality": asdict(self.quality),
            **{k: v for k, v in ep.meta.items() if isinstance(v, (str, int, float, bool, type(None)))},
        }
        return Episode(
            key=make_key(ep.source, ep.id),
            frames=ep.frames,
            gripper=track.xyz,
            object=obj,
            closed=events.closed_flags(T, grasp, release),
            mask=mask,
            K=geometry.K,
            meta=meta,
        )

"""The synthetic tabletop world: exactly labelled pick-and-place episodes, the demo scene, the curation source."""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

import md3d
from md3d.data.episodes.schema import Episode, make_key
from md3d.data.synthetic.render import GRIPPER_ID, Frame, SceneRenderer, part_instance_id
from md3d.data.synthetic.scene_gen import (
    GRIPPER_COLOURS,
    OBJECT_COLOURS,
    Box,
    Camera,
    GripperSpec,
    Part,
    Scene,
    SceneConfig,
    bowl,
    image_size_pair,
    intrinsics,
    look_at,
    sample_scene,
    sphere,
)
from md3d.errors import DataError, InputError, PlanningError
from md3d.utils.plain import to_plain
from md3d.utils.registry import gripper_radius as shipped_gripper_radius

log = logging.getLogger(__name__)

SOURCE = "synthetic"
# World box (metres, table top at z = 0) that the exact occupancy grid covers.
WORKSPACE = (np.array([-0.3, -0.2, -0.03]), np.array([0.3, 0.36, 0.3]))


@dataclass
class SyntheticConfig:
    """Settings of the synthetic episode generator (sizes in metres, image_size in pixels)."""

    image_size: tuple[int, int] = (128, 128)
    num_frames: int = 14
    fps: float = 5.0
    grid_size: int = 64
    gripper_radius: float = field(default_factory=shipped_gripper_radius)  # conf/gripper_radius.yaml's
    max_attempts: int = 8
    nthreads: int = 0
    planner: dict | None = None
    velocity: dict | None = None
    scene: dict = field(default_factory=dict)
    # "other_object": the same scene and first frame, but a distractor is the object to pick (a trajectory
    # the first frame does not suggest: the evaluation's test that a model follows its condition).
    counterfactual: str = "none"

    @classmethod
    def from_any(cls, cfg: SyntheticConfig | dict | None) -> SyntheticConfig:
        """Accept a config, a plain dict / DictConfig (Hydra), or None for the defaults."""
        if isinstance(cfg, cls):
            return cfg
        d = to_plain(cfg) or {}
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise InputError(f"synthetic config: unknown keys {sorted(unknown)}")
        out = cls(**d)
        out.image_size = image_size_pair(out.image_size)
        if out.num_frames < 2:
            raise InputError(f"num_frames: expected >= 2, got {out.num_frames}")
        if out.counterfactual not in ("none", "other_object"):
            raise InputError(f"counterfactual: expected none or other_object, got {out.counterfactual!r}")
        return out

    def scene_config(self) -> SceneConfig:
        """The scene sampler's config at this generator's image size."""
        return SceneConfig.from_dict({**self.scene, "image_size": self.image_size})


# ----------------------------------------------------------------------------------------- occupancy
def exact_occupancy(scene: Scene, grid_size: int = 64):  # noqa: ANN201 - (OccupancyGrid, np.ndarray)
    """The scene's exact occupancy as a camera-frame OccupancyGrid, and the picked object's own voxels.

    Every voxel centre is tested against the primitives' analytic inside tests; everything below the table
    top counts as occupied. The grid is cubic and covers the camera-frame box around WORKSPACE.
    """
    from md3d.planning import OccupancyGrid

    cam = scene.camera
    lo_w, hi_w = WORKSPACE
    corners = np.array([[x, y, z] for x in (lo_w[0], hi_w[0]) for y in (lo_w[1], hi_w[1])
                        for z in (lo_w[2], hi_w[2])])
    cc = cam.world_to_cam(corners)
    lo, hi = cc.min(0), cc.max(0)
    voxel = float(np.max(hi - lo) / grid_size)
    origin = (lo + hi) / 2 - voxel * grid_size / 2
    idx = np.stack(np.meshgrid(*[np.arange(grid_size)] * 3, indexing="ij"), -1).reshape(-1, 3)
    pts_w = cam.cam_to_world(origin + (idx + 0.5) * voxel)
    occ = pts_w[:, 2] <= 0.0
    obj = np.zeros(len(pts_w), bool)
    for i, part in enumerate(scene.parts):
        plo, phi = part.shape.bounds()
        near = np.flatnonzero(np.all((pts_w >= plo - 1e-9) & (pts_w <= phi + 1e-9), axis=1))
        inside = near[part.shape.contains(pts_w[near])]
        occ[inside] = True
        if i == scene.object_index:
            obj[inside] = True
    shape = (grid_size,) * 3
    object_voxels = obj.reshape(shape)
    grid = OccupancyGrid(occ.reshape(shape), origin, voxel, extras={"object_voxels": object_voxels})
    return grid, object_voxels


# ----------------------------------------------------------------------------------------- episodes
@dataclass
class SyntheticSample:
    """A generated episode together with what made it (scene, plan, grid) and the rendered depth/ids."""

    episode: Episode
    scene: Scene
    plan: Any
    grid: Any
    frames: list[Frame]


def object_radius(shape: Box | Any) -> float:
    """The paper's object radius: the largest edge of the object's bounding box."""
    lo, hi = shape.bounds()
    return float(np.max(hi - lo))


def carried_track(centre: np.ndarray, gripper: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """Object centre per frame: at rest, rigidly carried while the gripper is closed, left where released.

    The grip is taken at the last open frame before the first closed one (where the gripper reached the
    grasp point), as in `md3d.planning`'s plans.
    """
    out = np.repeat(np.asarray(centre, np.float64)[None], len(gripper), 0)
    grasp = np.flatnonzero(closed)
    if len(grasp) == 0:
        return out
    g0 = grasp[0]
    offset = centre - gripper[max(g0 - 1, 0)]
    pos = np.asarray(centre, np.float64)
    for t in range(g0, len(gripper)):
        if closed[t]:
            pos = gripper[t] + offset
        out[t] = pos
    return out


def _transitions(closed: np.ndarray) -> tuple[int, int]:
    t = len(closed)
    on = np.flatnonzero(closed)
    if len(on) == 0:
        return t, t
    after = np.flatnonzero(~closed[on[0]:])
    return int(on[0]), int(on[0] + after[0]) if len(after) else t


def instruction_for(scene: Scene, rng: np.random.Generator) -> str:
    """A templated instruction naming the object and the target."""
    tgt = scene.target.name
    prep = "in" if tgt.endswith("bowl") else "on"
    templates = [f"put the {{o}} {prep} the {{t}}", f"place the {{o}} {prep} the {{t}}",
                 "move the {o} to the {t}", f"pick up the {{o}} and put it {prep} the {{t}}"]
    return templates[int(rng.integers(len(templates)))].format(o=scene.object.name, t=tgt)


def _plan(scene: Scene, cfg: SyntheticConfig):  # noqa: ANN202
    from md3d.planning import make_config, plan_pick_and_place

    grid, object_voxels = exact_occupancy(scene, cfg.grid_size)
    cam = scene.camera
    config = make_config(cfg.planner, cfg.velocity) if (cfg.planner or cfg.velocity) else None
    plan = plan_pick_and_place(
        grid,
        start=cam.world_to_cam(np.asarray(scene.gripper_start)),
        grasp=cam.world_to_cam(np.asarray(scene.object.shape.centre)),
        place=cam.world_to_cam(np.asarray(scene.place_xyz)),
        num_frames=cfg.num_frames, object_voxels=object_voxels, config=config,
        object_centre=cam.world_to_cam(np.asarray(scene.object.shape.centre)),
    )
    return plan, grid


def with_other_object(scene: Scene, rng: np.random.Generator) -> Scene:
    """The scene with a distractor (drawn by `rng`) as the object to pick; it is placed on the same target.

    Parts, camera and light are unchanged, so the first frame is the same image."""
    distractors = [i for i, p in enumerate(scene.parts)
                   if p.kind == "object" and i not in (scene.object_index, scene.target_index)]
    if not distractors:
        raise PlanningError(f"counterfactual other_object: scene {scene.seed} has no other object")
    k = int(distractors[rng.integers(len(distractors))])

    def half_height(i: int) -> float:
        lo, hi = scene.parts[i].shape.bounds()
        return float(hi[2] - lo[2]) / 2

    x, y, z = scene.place_xyz
    place = (x, y, z - half_height(scene.object_index) + half_height(k))
    shape = scene.parts[k].shape
    gripper = replace(scene.gripper, closed_gap=shape.extent_along(np.array([1.0, 0.0, 0.0])))
    return replace(scene, object_index=k, place_xyz=place, gripper=gripper)


def generate(seed: int, cfg: SyntheticConfig | dict | None = None, key: str | None = None) -> SyntheticSample:
    """Sample a scene, plan the pick-and-place on its exact occupancy, render it: same seed, same episode."""
    cfg = SyntheticConfig.from_any(cfg)
    rng = np.random.default_rng(seed)
    scene_cfg = cfg.scene_config()
    errors = []
    for _attempt in range(cfg.max_attempts):
        scene = sample_scene(rng, scene_cfg, seed=seed)
        try:
            if cfg.counterfactual == "other_object":
                scene = with_other_object(scene, np.random.default_rng([seed, 1]))
            plan, grid = _plan(scene, cfg)
            break
        except PlanningError as exc:
            errors.append(str(exc))
    else:
        raise DataError(f"synthetic seed {seed}: no plannable scene in {cfg.max_attempts} tries ({errors[-1]})")
    cam = scene.camera
    gripper = np.asarray(plan.gripper_xyz, np.float64)
    closed = np.asarray(plan.gripper_closed, bool)
    obj = np.asarray(plan.object_xyz, np.float64)
    renderer = SceneRenderer(scene, nthreads=cfg.nthreads)
    frames = [renderer.render(g, bool(c), o) for g, c, o in zip(gripper, closed, obj, strict=True)]
    grasp_frame, release_frame = _transitions(closed)
    meta = {
        "instruction": instruction_for(scene, rng),
        "object_name": scene.object.name,
        "target_name": scene.target.name,
        "fps": float(cfg.fps),
        "source": SOURCE,
        "grasp_frame": grasp_frame,
        "release_frame": release_frame,
        "object_radius": object_radius(scene.object.shape),
        "gripper_radius": float(cfg.gripper_radius),
        "image_size": [cam.height, cam.width],
        "estimators": {"labels": "synthetic-exact", "md3d": md3d.__version__},
        "gripper_rgb": [int(c) for c in scene.gripper.rgb],
        "object_rgb": [int(c) for c in scene.object.rgb],
        "scene_seed": int(seed),
        "obstacle": scene.obstacle,
        "num_objects": sum(p.kind == "object" for p in scene.parts),
        "planner_adjustments": [str(a) for a in getattr(plan, "adjustments", [])],
    }
    episode = Episode(
        key=key or make_key(SOURCE, seed),
        frames=np.stack([f.rgb for f in frames]),
        gripper=gripper.astype(np.float32),
        object=obj.astype(np.float32),
        closed=closed,
        mask=frames[0].instance == part_instance_id(scene.object_index),
        K=cam.K.astype(np.float32),
        meta=meta,
    )
    return SyntheticSample(episode=episode, scene=scene, plan=plan, grid=grid, frames=frames)


def make_episode(seed: int, cfg: SyntheticConfig | dict | None = None, key: str | None = None) -> Episode:
    """One exactly labelled synthetic pick-and-place Episode for `seed`."""
    return generate(seed, cfg, key).episode


def episode_seed(seed: int, index: int) -> int:
    """The scene seed of episode `index` of a run seeded `seed` (independent streams, no collisions)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, np.uint32)[0])


def render(scene: Scene, gripper_xyz: np.ndarray | None = None, closed: bool = False,
           object_xyz: np.ndarray | None = None, nthreads: int = 0) -> Frame:
    """Render one view of a scene (rgb uint8, depth float32 metres, instance ids) with camera-frame parts.

    For many frames of one scene, keep a `SceneRenderer` (it casts the static geometry once).
    """
    return SceneRenderer(scene, nthreads=nthreads).render(gripper_xyz, closed, object_xyz)


# ----------------------------------------------------------------------------------------- demo scene
@dataclass
class DemoScene:
    """A fixed scene for the demo and perception's `synthetic` scene source (camera frame, metres)."""

    rgb: np.ndarray
    depth: np.ndarray
    K: np.ndarray
    instance: np.ndarray
    clicks: dict[str, tuple[int, int]]  # object, target, gripper: (u, v) pixels
    occupancy: Any  # OccupancyGrid, object voxels in extras["object_voxels"]
    object_voxels: np.ndarray
    object_mask: np.ndarray
    instruction: str
    object_centre: np.ndarray
    place_point: np.ndarray
    gripper_start: np.ndarray
    object_radius: float
    gripper_rgb: tuple[int, int, int]
    object_rgb: tuple[int, int, int]
    scene: Scene


def _demo_layout(image_size: tuple[int, int]) -> Scene:
    h, w = image_size
    look = np.array([0.0, 0.06, 0.0])
    eye = look + 0.56 * np.array([0.0, -np.cos(np.radians(50)), np.sin(np.radians(50))])
    cam = Camera(K=intrinsics(h, w, 54.3), R=look_at(eye, look), eye=eye, height=h, width=w)
    cube = Box((-0.11, 0.04, 0.022), (0.044, 0.044, 0.044), 0.3)
    parts = (
        Part("table", "table", Box((0.0, 0.3, -0.02), (2.0, 2.0, 0.04)), (170, 130, 90)),
        Part("back wall", "wall", Box((0.0, 0.42, 0.3), (2.0, 0.04, 0.6)), (210, 210, 200)),
        Part("red cube", "object", cube, OBJECT_COLOURS["red"]),
        Part("blue bowl", "target", bowl(0.12, 0.06, 0.07, 0.045), OBJECT_COLOURS["blue"]),
        Part("wall", "obstacle", Box((0.005, 0.05, 0.045), (0.16, 0.016, 0.09), np.pi / 2 + 0.05), (140, 140, 140)),
        Part("yellow ball", "object", sphere(-0.04, 0.2, 0.025), OBJECT_COLOURS["yellow"]),
        Part("green block", "object", Box((0.1, 0.22, 0.03), (0.04, 0.05, 0.06), -0.3), OBJECT_COLOURS["green"]),
    )
    return Scene(parts=parts, object_index=2, target_index=3, place_xyz=(0.12, 0.06, 0.008 + 0.022 + 0.004),
                 gripper_start=(-0.02, 0.12, 0.19), camera=cam,
                 gripper=GripperSpec(rgb=GRIPPER_COLOURS[0], closed_gap=cube.extent_along(np.array([1.0, 0, 0]))),
                 light_dir=tuple(np.array([0.35, -0.3, 0.89]) / np.linalg.norm([0.35, -0.3, 0.89])),
                 seed=7, obstacle="wall")


def _nearest_pixel(mask: np.ndarray, uv: np.ndarray) -> tuple[int, int]:
    vs, us = np.nonzero(mask)
    if len(us) == 0:
        raise DataError("demo scene: a clicked part is not visible")
    i = int(np.argmin((us - uv[0]) ** 2 + (vs - uv[1]) ** 2))
    return int(us[i]), int(vs[i])


def demo_scene(image_size: int | tuple[int, int] = 256, grid_size: int = 64) -> DemoScene:
    """The fixed demo scene: a red cube, a wall, a blue bowl behind it, distractors, the gripper above."""
    from md3d.geometry import project

    scene = _demo_layout(image_size_pair(image_size))
    cam = scene.camera
    start = cam.world_to_cam(np.asarray(scene.gripper_start))
    frame = SceneRenderer(scene).render(start, False, None)
    grid, obj_vox = exact_occupancy(scene, grid_size)
    centre = cam.world_to_cam(np.asarray(scene.object.shape.centre))
    place = cam.world_to_cam(np.asarray(scene.place_xyz))
    uv, _ = project(np.stack([centre, place, start]), cam.K)
    obj_mask = frame.instance == part_instance_id(scene.object_index)
    clicks = {
        "object": _nearest_pixel(obj_mask, uv[0]),
        "target": _nearest_pixel(frame.instance == part_instance_id(scene.target_index), uv[1]),
        "gripper": _nearest_pixel(frame.instance == GRIPPER_ID, uv[2]),
    }
    return DemoScene(
        rgb=frame.rgb, depth=frame.depth, K=cam.K.astype(np.float32), instance=frame.instance, clicks=clicks,
        occupancy=grid, object_voxels=obj_vox, object_mask=obj_mask,
        instruction="put the red cube in the blue bowl", object_centre=centre, place_point=place,
        gripper_start=start, object_radius=object_radius(scene.object.shape),
        gripper_rgb=scene.gripper.rgb, object_rgb=scene.object.rgb, scene=scene,
    )


# ----------------------------------------------------------------------------------------- curation source
class SyntheticSource:
    """Curation source of `num_episodes` synthetic episodes; episode i uses scene seed episode_seed(seed, i)."""

    name = SOURCE

    def __init__(self, num_episodes: int, seed: int = 0, world: SyntheticConfig | dict | None = None) -> None:
        if int(num_episodes) < 1:
            raise InputError(f"num_episodes: expected >= 1, got {num_episodes}")
        self.num_episodes, self.seed = int(num_episodes), int(seed)
        self.world = SyntheticConfig.from_any(world)

    def __len__(self) -> int:
        return self.num_episodes

    def iter_episodes(self, slice_index: int = 0, num_slices: int = 1) -> Iterator[Episode]:
        """Episodes i = slice_index, slice_index + num_slices, ... in order."""
        for i in range(slice_index, self.num_episodes, num_slices):
            yield make_episode(episode_seed(self.seed, i), self.world, key=make_key(SOURCE, f"{self.seed}_{i:06d}"))

    def describe(self) -> dict[str, Any]:
        """Generator settings recorded in the manifest (and printed by dry runs)."""
        world = asdict(self.world)
        world["image_size"] = list(world["image_size"])
        return {"source": SOURCE, "num_episodes": self.num_episodes, "seed": self.seed, "world": world}


def ensure_synthetic_shards(out_dir: str | os.PathLike, num_episodes: int = 32, seed: int = 0,
                            resolution: int | tuple[int, int] = 64, num_frames: int = 14,
                            val_fraction: float = 0.125, max_count: int = 8, progress: bool = False) -> Path:
    """Generate a small synthetic shard set in out_dir unless its manifest exists; return out_dir.

    Only where no folder (or an empty one) exists: a folder with files but no manifest is refused (DataError).

    The folder appears atomically (built under a temporary name, then renamed), so concurrent callers and
    interrupted runs never leave a half-written dataset. An existing manifest with other settings is kept
    (with a warning): delete the folder to regenerate.
    """
    from md3d.data.curation.runner import SHARDS_KIND, curate
    from md3d.data.episodes.shards import read_manifest
    from md3d.errors import DataError
    from md3d.utils.atomic import MARKER, atomic_dir

    out = Path(out_dir)
    source = SyntheticSource(num_episodes, seed, {"image_size": resolution, "num_frames": num_frames})
    if (out / "manifest.json").is_file():
        have = read_manifest(out).get("generator", {}).get("source", {})
        if have != to_plain(source.describe()):
            log.warning("%s: keeping existing synthetic shards made with other settings", out)
        return out
    if out.is_dir() and any(e.name != MARKER for e in out.iterdir()):
        raise DataError(f"data.generate: {out} already holds files but no manifest.json (an interrupted "
                        "curation?); md3d generates synthetic shards only where no folder exists and never "
                        "touches one with files: point data.train_shards elsewhere or finish/remove it yourself")
    with atomic_dir(out, kind=SHARDS_KIND) as tmp:
        curate(source, tmp, val_fraction=val_fraction, max_count=max_count, shuffle_seed=seed, progress=progress)
    return out

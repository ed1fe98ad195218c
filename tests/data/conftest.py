"""Fixtures for the data tests: small rendered episodes (64x64, few frames) and tiny shard folders."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.data.episodes.schema import Episode, make_key
from md3d.data.synthetic.render import SceneRenderer, part_instance_id
from md3d.data.synthetic.scene_gen import SceneConfig, sample_scene
from md3d.data.synthetic.world import carried_track


def rendered_episode(seed: int, size: int = 64, num_frames: int = 6, latents: bool = False) -> Episode:
    """A rendered episode whose gripper follows a straight scripted track (independent of the planner)."""
    rng = np.random.default_rng(seed)
    scene = sample_scene(rng, SceneConfig(image_size=(size, size)), seed=seed)
    cam = scene.camera
    start = cam.world_to_cam(np.asarray(scene.gripper_start))
    centre = cam.world_to_cam(np.asarray(scene.object.shape.centre))
    place = cam.world_to_cam(np.asarray(scene.place_xyz))
    half = num_frames // 2
    gripper = np.concatenate([np.linspace(start, centre, half), np.linspace(centre, place, num_frames - half)])
    closed = np.arange(num_frames) >= half - 1
    obj = carried_track(centre, gripper, closed)
    r = SceneRenderer(scene, nthreads=1)
    frames = [r.render(g, c, o) for g, c, o in zip(gripper, closed, obj, strict=True)]
    meta = {"instruction": f"put the {scene.object.name} on the {scene.target.name}", "object_name": scene.object.name,
            "fps": 5.0, "source": "synthetic", "grasp_frame": half - 1, "release_frame": num_frames,
            "object_radius": 0.05, "gripper_radius": 0.03, "image_size": [size, size],
            "estimators": {"labels": "synthetic-exact"}, "gripper_rgb": list(scene.gripper.rgb)}
    lat = {"svd_tiny": rng.standard_normal((num_frames, 4, size // 8, size // 8)).astype(np.float32)} if latents else {}
    return Episode(key=make_key("synthetic", f"t{seed}"), frames=np.stack([f.rgb for f in frames]),
                   gripper=gripper, object=obj, closed=closed,
                   mask=frames[0].instance == part_instance_id(scene.object_index), K=cam.K, meta=meta, latents=lat)


@pytest.fixture(scope="session")
def small_episodes() -> list[Episode]:
    """Six scripted 64x64x6 episodes."""
    return [rendered_episode(s) for s in range(6)]


@pytest.fixture(scope="session")
def make_rendered_episode():
    """The `rendered_episode(seed, size, num_frames, latents)` factory."""
    return rendered_episode

"""Scene sampling and ray-cast rendering: determinism, depth/ids consistent with the geometry, exact occupancy."""

from __future__ import annotations

import numpy as np

from md3d.data.synthetic.render import GRIPPER_ID, SceneRenderer, part_instance_id
from md3d.data.synthetic.scene_gen import SceneConfig, bowl, sample_scene
from md3d.data.synthetic.world import exact_occupancy
from md3d.geometry import unproject


def _scene(seed, size=64):
    return sample_scene(np.random.default_rng(seed), SceneConfig(image_size=(size, size)), seed=seed)


def test_scene_sampling_is_seeded():
    a, b, c = _scene(5), _scene(5), _scene(6)
    assert [p.name for p in a.parts] == [p.name for p in b.parts]
    assert np.array_equal(a.camera.K, b.camera.K) and np.array_equal(a.camera.R, b.camera.R)
    assert not np.array_equal(a.camera.R, c.camera.R)
    for s in (a, c):
        names = [p.name for p in s.parts if p.kind in ("object", "target")]
        assert 2 <= sum(p.kind == "object" for p in s.parts) <= 6 and len(set(names)) == len(names)


def test_render_outputs_and_depth_matches_geometry():
    scene = _scene(3, 96)
    cam = scene.camera
    r = SceneRenderer(scene, nthreads=1)
    g = cam.world_to_cam(np.asarray(scene.gripper_start))
    f = r.render(g, False, None)
    assert f.rgb.shape == (96, 96, 3) and f.rgb.dtype == np.uint8
    assert f.depth.dtype == np.float32 and f.instance.dtype == np.uint8
    ids = set(np.unique(f.instance))
    assert {part_instance_id(scene.object_index), part_instance_id(scene.target_index), GRIPPER_ID} <= ids
    # Every pixel's 3D point (from metric depth) lies on the part its id names.
    pts = cam.cam_to_world(unproject(f.depth, cam.K).reshape(-1, 3))
    inst = f.instance.reshape(-1)
    for i, part in enumerate(scene.parts):
        sel = inst == part_instance_id(i)
        if sel.any():
            lo, hi = part.shape.bounds()
            inside = np.all((pts[sel] >= lo - 2e-3) & (pts[sel] <= hi + 2e-3), axis=1)
            assert inside.mean() > 0.99, part.name
    # Moving the object moves its pixels; the static cache is reused.
    centre = cam.world_to_cam(np.asarray(scene.object.shape.centre))
    f2 = r.render(None, False, centre + cam.world_dir_to_cam(np.array([0.0, 0.0, 0.1])))
    oid = part_instance_id(scene.object_index)
    v1 = np.nonzero(f.instance == oid)[0].mean()
    v2 = np.nonzero(f2.instance == oid)[0].mean()
    assert v2 < v1 - 2  # lifted 10 cm: higher in the image
    assert GRIPPER_ID not in np.unique(f2.instance)


def test_shading_keeps_the_part_colour():
    scene = _scene(4, 64)
    f = SceneRenderer(scene).render(scene.camera.world_to_cam(np.asarray(scene.gripper_start)), True, None)
    px = f.rgb[f.instance == GRIPPER_ID].astype(float)
    chroma = px / np.maximum(px.sum(1, keepdims=True), 1)
    ref = np.asarray(scene.gripper.rgb, float) / sum(scene.gripper.rgb)
    assert np.abs(chroma - ref).max() < 0.03


def test_lathe_inside_test_is_exact():
    b = bowl(0.0, 0.0, 0.07, 0.05)
    pts = np.array([[0.0, 0.0, 0.004], [0.0, 0.0, 0.02], [0.0675, 0.0, 0.0495], [0.2, 0, 0.01], [0, 0, -0.001]])
    assert b.contains(pts).tolist() == [True, False, True, False, False]


def test_exact_occupancy():
    scene = _scene(8)
    grid, obj = exact_occupancy(scene, 48)
    cam = scene.camera
    assert grid.shape == (48, 48, 48) and obj.shape == grid.shape and obj.any()
    assert not (obj & ~grid.occupied).any()
    centre = cam.world_to_cam(np.asarray(scene.object.shape.centre))
    i, j, k = grid.voxel_index(centre)
    assert obj[i, j, k] and grid.occupied[i, j, k]
    free = cam.world_to_cam(np.array([scene.gripper_start, [0.0, 0.05, -0.05]]))
    ijk = grid.voxel_index(free)
    assert not grid.occupied[tuple(ijk[0])] and grid.occupied[tuple(ijk[1])]

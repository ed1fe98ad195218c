"""Synthetic episodes: labels agree with the rendered pixels, the object is carried only while grasped, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.data.episodes.schema import REQUIRED_META
from md3d.data.synthetic.render import GRIPPER_ID, part_instance_id
from md3d.data.synthetic.world import SyntheticSource, demo_scene, episode_seed, generate, make_episode
from md3d.geometry import project

CFG = {"image_size": 64, "num_frames": 10, "nthreads": 1}


@pytest.fixture(scope="module")
def samples():
    return [generate(s, CFG) for s in (0, 1, 2)]


def _gripper_coloured(frame: np.ndarray, rgb) -> np.ndarray:
    px = frame.astype(float)
    chroma = px / np.maximum(px.sum(-1, keepdims=True), 1)
    ref = np.asarray(rgb, float) / sum(rgb)
    return (np.abs(chroma - ref).max(-1) < 0.04) & (px.sum(-1) > 60)


def test_projected_gripper_lands_on_the_gripper(samples):
    """The finger midpoint projects onto gripper-coloured pixels or between the two fingers, every frame."""
    for smp in samples:
        ep, spec = smp.episode, smp.scene.gripper
        uv, z = project(ep.gripper, ep.K)
        reach = ep.K[0, 0] * (spec.open_gap / 2 + spec.finger_thickness) / z + 1
        for t in range(ep.num_frames):
            mask = _gripper_coloured(ep.frames[t], ep.meta["gripper_rgb"])
            assert mask.sum() > 5, f"{ep.key} frame {t}: no gripper pixels"
            u, v = np.rint(uv[t]).astype(int)
            rows = mask[max(v - 1, 0):v + 2]
            on = mask[v, u]
            left = rows[:, max(0, int(u - reach[t])):u].any()
            right = rows[:, u + 1:int(u + reach[t]) + 1].any()
            assert on or (left and right), f"{ep.key} frame {t}: gripper label at {(u, v)} not on the gripper"


def test_projected_object_centre_inside_object_pixels(samples):
    for smp in samples:
        ep = smp.episode
        oid = part_instance_id(smp.scene.object_index)
        uv, _ = project(ep.object, ep.K)
        for t, frame in enumerate(smp.frames):
            u, v = np.rint(uv[t]).astype(int)
            hit = frame.instance[v, u]
            # Only the gripper may stand in front of the object's centre (fingers/palm over a carried object).
            assert hit == oid or hit == GRIPPER_ID, f"{ep.key} frame {t}: centre lands on id {hit}"
        u, v = np.rint(uv[0]).astype(int)
        assert ep.mask[v, u] and np.array_equal(ep.mask, smp.frames[0].instance == oid)


def test_object_is_carried_only_while_grasped(samples):
    for smp in samples:
        ep = smp.episode
        g, r = ep.meta["grasp_frame"], ep.meta["release_frame"]
        assert 0 < g < r <= ep.num_frames
        assert not ep.closed[:g].any() and ep.closed[g:r].all() and not ep.closed[r:].any()
        assert np.array_equal(ep.object[:g], np.repeat(ep.object[:1], g, 0)), "object moved before the grasp"
        offset = ep.object[g - 1:r] - ep.gripper[g - 1:r]  # grip taken where the gripper reached the object
        assert np.allclose(offset, offset[0], atol=1e-5), "object not rigid with the gripper while carried"
        assert np.allclose(ep.object[r:], ep.object[r - 1], atol=1e-6), "object moved after the release"
        assert np.linalg.norm(ep.object[-1] - ep.object[0]) > 0.1
        # The rendered object pixels move with it.
        oid = part_instance_id(smp.scene.object_index)
        c0 = np.argwhere(smp.frames[0].instance == oid).mean(0)
        c1 = np.argwhere(smp.frames[-1].instance == oid).mean(0)
        assert np.linalg.norm(c1 - c0) > 5


def test_meta_and_place(samples):
    for smp in samples:
        ep = smp.episode
        assert set(REQUIRED_META) <= set(ep.meta)
        m = ep.meta
        assert m["source"] == "synthetic" and m["estimators"]["labels"] == "synthetic-exact"
        assert m["image_size"] == [64, 64] and ep.frames.shape == (10, 64, 64, 3)
        assert m["object_name"] in m["instruction"] and m["target_name"] in m["instruction"]
        assert len(m["gripper_rgb"]) == 3 and len(m["object_rgb"]) == 3 and m["scene_seed"] in (0, 1, 2)
        place = smp.scene.camera.world_to_cam(np.asarray(smp.scene.place_xyz))
        assert np.linalg.norm(ep.object[-1] - place) < 2.5 * smp.grid.voxel_size


def test_same_seed_same_episode(samples):
    again = make_episode(1, CFG)
    ref = samples[1].episode
    assert again.key == ref.key and again.meta == ref.meta
    for name in ("frames", "gripper", "object", "closed", "mask", "K"):
        assert np.array_equal(getattr(again, name), getattr(ref, name)), name
    assert not np.array_equal(samples[0].episode.gripper, ref.gripper)


def test_source_slices_partition_the_episodes():
    src = SyntheticSource(3, seed=4, world=CFG)
    assert src.describe()["num_episodes"] == 3
    a = [e.key for e in src.iter_episodes(0, 2)]
    b = [e.key for e in src.iter_episodes(1, 2)]
    assert a == ["synthetic-4_000000", "synthetic-4_000002"] and b == ["synthetic-4_000001"]
    assert len({episode_seed(4, i) for i in range(1000)}) == 1000


def test_demo_scene_clicks_and_occupancy():
    demo = demo_scene(96)
    assert demo.rgb.shape == (96, 96, 3) and demo.depth.shape == (96, 96) and demo.K.shape == (3, 3)
    sc = demo.scene
    for name, iid in (("object", part_instance_id(sc.object_index)), ("target", part_instance_id(sc.target_index)),
                      ("gripper", GRIPPER_ID)):
        u, v = demo.clicks[name]
        assert demo.instance[v, u] == iid, name
    i, j, k = demo.occupancy.voxel_index(demo.object_centre)
    assert demo.object_voxels[i, j, k] and not demo.occupancy.occupied[tuple(demo.occupancy.voxel_index(
        demo.gripper_start))]
    assert "red cube" in demo.instruction


def test_counterfactual_other_object_keeps_the_first_frame_and_picks_a_distractor():
    """counterfactual=other_object: same scene and first frame, another object picked and carried."""
    from md3d.errors import InputError

    for seed in range(6):
        base = generate(seed, CFG)
        if base.episode.meta["num_objects"] < 2:
            continue
        other = generate(seed, {**CFG, "counterfactual": "other_object"})
        a, b = base.episode, other.episode
        assert np.array_equal(a.frames[0], b.frames[0])
        assert other.scene.object_index != base.scene.object_index
        assert other.scene.object.kind == "object" and not np.array_equal(a.mask, b.mask)
        assert b.mask.any() and not (a.mask & b.mask).any()
        assert not np.allclose(a.object[0], b.object[0])  # the other object's centre
        assert a.meta["instruction"] != b.meta["instruction"]
        break
    else:
        pytest.skip("no scene with a distractor among the first seeds")
    with pytest.raises(InputError, match="counterfactual"):
        generate(0, {**CFG, "counterfactual": "mirror"})

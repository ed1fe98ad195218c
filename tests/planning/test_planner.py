"""plan_pick_and_place: safety, endpoints, length/smoothness, carried object, determinism, bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from md3d.errors import InputError, PlanningError
from md3d.planning import OccupancyGrid, Plan, PlannerConfig, compute_sdf, make_config, plan_pick_and_place
from md3d.planning.optimize import trajectory_loss
from md3d.planning.polyline import path_length, resample_polyline
from md3d.planning.scenes import cluttered_scene, tabletop_scene
from md3d.planning.sdf import sample_sdf
from md3d.planning.velocity import get_profile
from tests.conftest import compose_config

UNIT = dict(w_len=1.0, w_acc=1.0, w_cur=1.0, w_col=1.0, eps=1e-6)  # only the unweighted terms are read

CONF = Path(__file__).resolve().parents[2] / "conf"


def test_plan_follows_the_contract(tabletop, tabletop_plan):
    s, plan = tabletop, tabletop_plan
    assert plan.gripper_xyz.shape == (49, 3) and plan.gripper_xyz.dtype == np.float32
    assert plan.object_xyz.shape == (49, 3) and plan.object_xyz.dtype == np.float32
    assert plan.gripper_closed.dtype == bool and plan.stage.dtype == np.int8
    assert len(plan.initial_paths) == len(plan.optimized_paths) == 3
    # stages run 0, 1, 2 in order, each with at least two frames; the gripper is closed exactly in stage 1
    assert (np.diff(plan.stage) >= 0).all() and set(plan.stage.tolist()) == {0, 1, 2}
    assert min(np.bincount(plan.stage)) >= 2
    np.testing.assert_array_equal(plan.gripper_closed, plan.stage == 1)
    np.testing.assert_allclose(plan.gripper_xyz[0], s.start, atol=1e-6)
    np.testing.assert_allclose(plan.gripper_xyz[-1], s.start, atol=1e-6)
    np.testing.assert_allclose(plan.gripper_xyz[plan.stage == 0][-1], s.grasp, atol=1e-6)
    np.testing.assert_allclose(plan.gripper_xyz[plan.stage == 1][-1], s.place, atol=1e-6)
    assert plan.adjustments == []
    assert set(plan.timings) >= {"sdf", "astar", "optimize", "retime", "total"}


def test_endpoints_are_kept_exactly(tabletop, tabletop_plan):
    s, plan = tabletop, tabletop_plan
    for path, (a, b) in zip(plan.optimized_paths + plan.initial_paths,
                            [(s.start, s.grasp), (s.grasp, s.place), (s.place, s.start)] * 2, strict=True):
        np.testing.assert_array_equal(path[0], a.astype(np.float32))
        np.testing.assert_array_equal(path[-1], b.astype(np.float32))


def test_paths_never_enter_an_occupied_voxel(tabletop, tabletop_plan, occupied_hits):
    s, plan = tabletop, tabletop_plan
    obstacles = s.grid.occupied & ~s.object_voxels
    for path in plan.optimized_paths + plan.initial_paths + [plan.gripper_xyz]:
        assert occupied_hits(s.grid, obstacles, path) == 0
    # the carried object's centre stays clear of everything but itself
    assert occupied_hits(s.grid, obstacles, plan.object_xyz[plan.stage == 1]) == 0


def test_safe_distance_kept_where_the_astar_path_had_it(tabletop, tabletop_plan):
    s, plan = tabletop, tabletop_plan
    cfg = PlannerConfig.shipped()
    sdf = compute_sdf(s.grid.occupied & ~s.object_voxels)
    for initial, optimised in zip(plan.initial_paths, plan.optimized_paths, strict=True):
        a = resample_polyline(s.grid.world_to_voxel(initial), 400)
        b = s.grid.world_to_voxel(optimised)
        sdf_a = sample_sdf(sdf, a)[0]
        sdf_b = sample_sdf(sdf, b)[0]
        # each optimised point is judged where the A* path passes closest to it
        nearest = np.argmin(np.linalg.norm(b[:, None] - a[None], axis=2), axis=1)
        safe_before = sdf_a[nearest] >= cfg.safe_distance_vox
        assert safe_before.sum() > len(b) // 2
        assert (sdf_b[safe_before] >= cfg.safe_distance_vox - 0.1).all()


def test_optimised_paths_are_shorter_and_smoother(tabletop, tabletop_plan):
    s, plan = tabletop, tabletop_plan
    sdf = compute_sdf(s.grid.occupied & ~s.object_voxels)
    for initial, optimised in zip(plan.initial_paths, plan.optimized_paths, strict=True):
        assert path_length(optimised) <= path_length(initial)
        before = trajectory_loss(resample_polyline(s.grid.world_to_voxel(initial), len(optimised)), sdf, 1, **UNIT)[2]
        after = trajectory_loss(s.grid.world_to_voxel(optimised), sdf, 1, **UNIT)[2]
        assert after["acc"] < before["acc"]
        assert after["cur"] < before["cur"]


def test_planned_speed_follows_the_sine_profile(tabletop_plan):
    plan = tabletop_plan
    expected = np.zeros(plan.num_frames)
    for k in range(3):
        frames = np.flatnonzero(plan.stage == k)
        frames = frames[frames > 0]
        n = len(frames)
        length = path_length(plan.optimized_paths[k])
        expected[frames] = get_profile("sine").speed((np.arange(n) + 0.5) / n) * length / n
    assert np.corrcoef(plan.speeds_after[1:], expected[1:])[0, 1] >= 0.95


def test_object_is_carried_rigidly(tabletop, tabletop_plan):
    s, plan = tabletop, tabletop_plan
    centre = s.grid.voxel_to_world(np.argwhere(s.object_voxels).mean(axis=0))
    offset = plan.object_xyz - plan.gripper_xyz
    carried = plan.stage == 1
    np.testing.assert_allclose(offset[carried], np.broadcast_to(centre - s.grasp, offset[carried].shape), atol=1e-5)
    np.testing.assert_allclose(plan.object_xyz[plan.stage == 0], np.broadcast_to(centre, (np.sum(plan.stage == 0), 3)),
                               atol=1e-6)
    np.testing.assert_allclose(plan.object_xyz[plan.stage == 2],
                               np.broadcast_to(s.place + centre - s.grasp, (np.sum(plan.stage == 2), 3)), atol=1e-6)


def test_carried_segment_keeps_the_object_radius_clear(tabletop):
    s = tabletop
    obstacles = s.grid.occupied & ~s.object_voxels
    sdf = compute_sdf(obstacles)
    wide = plan_pick_and_place(s.grid, s.start, s.grasp, s.place, object_voxels=s.object_voxels,
                               object_radius_vox=4.0)
    narrow = plan_pick_and_place(s.grid, s.start, s.grasp, s.place, object_voxels=s.object_voxels,
                                 object_radius_vox=0.0)
    def clearance_over_wall(plan):
        path = s.grid.world_to_voxel(plan.optimized_paths[1])
        values = sample_sdf(sdf, path)[0]
        return values[len(values) // 4 : 3 * len(values) // 4].min()  # away from the table-top endpoints
    assert clearance_over_wall(wide) >= PlannerConfig.shipped().safe_distance_vox + 4.0 - 0.1
    assert clearance_over_wall(wide) > clearance_over_wall(narrow) + 2.0


def test_same_inputs_give_the_same_plan(tabletop, tabletop_plan):
    s = tabletop
    again = plan_pick_and_place(s.grid, s.start, s.grasp, s.place, num_frames=49, object_voxels=s.object_voxels)
    for name in ("gripper_xyz", "object_xyz", "gripper_closed", "stage", "speeds_before", "speeds_after"):
        np.testing.assert_array_equal(getattr(again, name), getattr(tabletop_plan, name))
    for a, b in zip(again.optimized_paths + again.initial_paths,
                    tabletop_plan.optimized_paths + tabletop_plan.initial_paths, strict=True):
        np.testing.assert_array_equal(a, b)


def test_plan_save_load_round_trip(tabletop_plan, tmp_path):
    path = tabletop_plan.save(tmp_path / "plan.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["plan.npz"]
    back = Plan.load(path)
    np.testing.assert_array_equal(back.gripper_xyz, tabletop_plan.gripper_xyz)
    np.testing.assert_array_equal(back.stage, tabletop_plan.stage)
    for a, b in zip(back.optimized_paths, tabletop_plan.optimized_paths, strict=True):
        np.testing.assert_array_equal(a, b)
    assert back.timings == tabletop_plan.timings and back.adjustments == tabletop_plan.adjustments


def _box_world():
    occ = np.zeros((20, 20, 20), dtype=bool)
    occ[:, :, :2] = True
    return OccupancyGrid(occ, np.zeros(3), 0.05)


def test_unreachable_goal_names_the_stage():
    grid = _box_world()
    shell = np.zeros(grid.shape, dtype=bool)
    shell[12:19, 12:19, 2:9] = True
    shell[13:18, 13:18, 2:8] = False
    grid.occupied |= shell
    inside = grid.voxel_to_world([15, 15, 4])
    outside_a, outside_b = grid.voxel_to_world([3, 3, 10]), grid.voxel_to_world([3, 15, 10])
    with pytest.raises(PlanningError, match="approach"):
        plan_pick_and_place(grid, outside_a, inside, outside_b)
    with pytest.raises(PlanningError, match="manipulate"):
        plan_pick_and_place(grid, outside_a, outside_b, inside)


def test_grasp_inside_the_object_without_object_voxels_is_moved(tabletop):
    s = tabletop
    plan = plan_pick_and_place(s.grid, s.start, s.grasp, s.place)  # the object is just another obstacle
    assert any(note.startswith("grasp moved") for note in plan.adjustments)
    grasp = plan.gripper_xyz[plan.stage == 0][-1]
    assert not s.grid.occupied[tuple(s.grid.voxel_index(grasp))]


def test_start_inside_an_obstacle_is_moved_and_reported(occupied_hits):
    grid = _box_world()
    grid.occupied[8:11, :, 2:12] = True  # a wall; the start is inside it
    start = grid.voxel_to_world([9.2, 5, 6])
    plan = plan_pick_and_place(grid, start, grid.voxel_to_world([3, 10, 4]), grid.voxel_to_world([15, 10, 4]))
    assert len(plan.adjustments) == 1 and plan.adjustments[0].startswith("start moved")
    moved = plan.gripper_xyz[0]
    assert not grid.occupied[tuple(grid.voxel_index(moved))]
    np.testing.assert_allclose(moved, grid.voxel_to_world([11, 5, 6]), atol=1e-6)  # the nearest free voxel
    np.testing.assert_allclose(plan.gripper_xyz[-1], moved, atol=1e-6)
    for path in plan.optimized_paths:
        assert occupied_hits(grid, grid.occupied, path) == 0


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("grasp", [9.0, 0.5, 0.5], "grasp: .* outside the grid"),
        ("start", [0.5, np.nan, 0.5], "start: expected finite"),
        ("place", [0.5, 0.5], "place: expected 3 numbers"),
        ("place", "here", "place: expected 3 numbers"),
    ],
)
def test_bad_points_raise_input_errors(field, value, match):
    grid = _box_world()
    points = dict(start=[0.2, 0.2, 0.5], grasp=[0.5, 0.5, 0.3], place=[0.8, 0.8, 0.3])
    points[field] = value
    with pytest.raises(InputError, match=match):
        plan_pick_and_place(grid, **points)


def test_other_bad_inputs():
    grid = _box_world()
    pts = ([0.2, 0.2, 0.5], [0.5, 0.5, 0.3], [0.8, 0.8, 0.3])
    with pytest.raises(InputError, match="num_frames"):
        plan_pick_and_place(grid, *pts, num_frames=5)
    with pytest.raises(InputError, match="object_voxels"):
        plan_pick_and_place(grid, *pts, object_voxels=np.zeros((3, 3, 3), bool))
    with pytest.raises(InputError, match="grid"):
        plan_pick_and_place(np.zeros((4, 4, 4)), *pts)
    with pytest.raises(InputError, match="unknown keys"):
        make_config({"clearance": 2})
    with pytest.raises(InputError, match="planner.method"):
        make_config({"name": "rrt"})
    with pytest.raises(InputError, match="velocity"):
        make_config(None, {"name": "cubic"})
    with pytest.raises(InputError, match="planner.lr"):
        make_config({"lr": "fast"})
    with pytest.raises(InputError, match="planner.iterations"):
        make_config({"iterations": 2.5})
    with pytest.raises(InputError, match="velocity.ramp"):
        make_config(None, {"name": "trapezoid", "ramp": 0.9})


@pytest.mark.parametrize("planner", ["astar_chomp", "astar", "linear"])
@pytest.mark.parametrize("velocity", ["sine", "trapezoid", "minjerk", "constant"])
def test_config_groups_build_and_plan(planner, velocity):
    cfg = make_config(compose_config(planner, group="planner"),
                      compose_config(velocity, group="velocity"))
    assert cfg.method == planner and cfg.velocity == velocity
    grid = _box_world()
    plan = plan_pick_and_place(grid, [0.2, 0.2, 0.5], [0.5, 0.5, 0.3], [0.8, 0.8, 0.3], num_frames=13, config=cfg)
    assert plan.gripper_xyz.shape == (13, 3)
    if planner == "linear":
        for path in plan.optimized_paths:
            d = np.diff(path, axis=0)
            np.testing.assert_allclose(np.cross(d[:-1], d[1:]), 0, atol=1e-6)
    if planner == "astar":
        for initial, optimised in zip(plan.initial_paths, plan.optimized_paths, strict=True):
            np.testing.assert_array_equal(initial, optimised)


def test_narrow_gap_drops_the_clearance_and_says_so(occupied_hits):
    grid = _box_world()
    grid.occupied[9:11, :, :] = True
    grid.occupied[9:11, 9:11, 8:10] = False  # a 2x2 voxel window: free, but nowhere 2 voxels from the wall
    a, b = grid.voxel_to_world([3, 10, 9]), grid.voxel_to_world([16, 10, 9])
    plan = plan_pick_and_place(grid, a, b, grid.voxel_to_world([16, 4, 9]))
    assert any("no path keeps 2 voxels" in note for note in plan.adjustments)
    for path in plan.optimized_paths:
        assert occupied_hits(grid, grid.occupied, path) == 0


def test_default_config_is_the_paper():
    cfg = make_config(None, None)
    assert cfg == PlannerConfig.shipped()
    assert (cfg.method, cfg.velocity, cfg.lr, cfg.curvature_eps) == ("astar_chomp", "sine", 0.1, 1e-6)
    yaml_cfg = make_config(compose_config("astar_chomp", group="planner"),
                           compose_config("sine", group="velocity"))
    assert yaml_cfg == cfg


@pytest.mark.parametrize("kind, seed", [("tabletop", 0), ("tabletop", 5), ("cluttered", 1), ("cluttered", 2)])
def test_safety_length_and_smoothness_across_scenes(kind, seed, occupied_hits):
    s = (tabletop_scene if kind == "tabletop" else cluttered_scene)(40, seed=seed)
    plan = plan_pick_and_place(s.grid, s.start, s.grasp, s.place, object_voxels=s.object_voxels)
    obstacles = s.grid.occupied & ~s.object_voxels
    sdf = compute_sdf(obstacles)
    for initial, optimised in zip(plan.initial_paths, plan.optimized_paths, strict=True):
        assert occupied_hits(s.grid, obstacles, optimised) == 0
        assert path_length(optimised) <= path_length(initial)
        before = trajectory_loss(resample_polyline(s.grid.world_to_voxel(initial), len(optimised)), sdf, 1, **UNIT)[2]
        after = trajectory_loss(s.grid.world_to_voxel(optimised), sdf, 1, **UNIT)[2]
        assert after["acc"] < before["acc"] and after["cur"] < before["cur"]

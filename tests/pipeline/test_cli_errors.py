"""Bad input to sample.py: one clear line on stderr, exit code 2, and no output folder left behind."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from .sample_helpers import REPO, compose_raw, user_overrides


def _fails(overrides, capsys, out, match):
    from md3d.pipeline.cli import main

    with pytest.raises(SystemExit) as exc:
        main(compose_raw(*overrides, f"out_dir={out}"))
    assert exc.value.code == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and match in err[0], err
    assert not out.exists(), "a failed run must not leave an output folder"
    assert not list(out.parent.glob(f".{out.name}.*")), "temporary folder left behind"
    return err[0]


def test_missing_and_unreadable_image(user_scene, tmp_path, capsys):
    _fails(user_overrides(user_scene, image=tmp_path / "nope.png"), capsys, tmp_path / "o1", "no such file")
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    _fails(user_overrides(user_scene, image=junk), capsys, tmp_path / "o2", "cannot read")


def test_empty_prompt_and_clicks(user_scene, tmp_path, capsys):
    _fails(user_overrides(user_scene, prompt="''"), capsys, tmp_path / "o1", "prompt")
    _fails(user_overrides(user_scene, object="[9999,10]"), capsys, tmp_path / "o2", "outside")


def test_click_on_the_table_segments_nothing(user_scene, tmp_path, capsys):
    _fails(user_overrides(user_scene, object="[30,220]", num_inference_steps=1), capsys, tmp_path / "o", "object")


def test_user_image_needs_a_point_map_source(user_scene, tmp_path, capsys):
    args = [a for a in user_overrides(user_scene) if not a.startswith("scene")]
    _fails(args, capsys, tmp_path / "o", "scene=depth")


@pytest.mark.slow
def test_unreachable_target(user_scene, tmp_path, capsys, monkeypatch):
    """A target walled in on every side (a shell of occupied voxels added to the real perceived scene)."""
    import dataclasses

    import md3d.pipeline.stages as stages
    from md3d.planning import OccupancyGrid

    perceive = stages.perceive

    def walled_in(cfg, inputs, report=stages.quiet):
        scene = perceive(cfg, inputs, report)
        grid = scene.grid
        c = np.floor(grid.world_to_voxel(scene.place_point) + 0.5).astype(int)
        occ = grid.occupied.copy()
        lo, hi = np.maximum(c - 4, 0), np.minimum(c + 5, np.array(occ.shape))
        occ[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
        occ[lo[0] + 1:hi[0] - 1, lo[1] + 1:hi[1] - 1, lo[2] + 1:hi[2] - 1] = False
        walled = OccupancyGrid(occupied=occ, origin=grid.origin, voxel_size=grid.voxel_size)
        return dataclasses.replace(scene, grid=walled, object_voxels=scene.object_voxels & ~occ)

    monkeypatch.setattr(stages, "perceive", walled_in)
    line = _fails(user_overrides(user_scene), capsys, tmp_path / "o", "unreachable")
    assert "manipulate" in line, line


def test_missing_checkpoint_and_bad_trajectory(user_scene, tmp_path, capsys):
    _fails(user_overrides(user_scene, ckpt=tmp_path / "no_ckpt"), capsys, tmp_path / "o1", "ckpt")
    traj = tmp_path / "t.npy"
    np.save(traj, np.zeros((5, 4)))
    _fails(user_overrides(user_scene, trajectory=traj), capsys, tmp_path / "o2", "(N, 3)")


@pytest.mark.slow
def test_cli_exit_code_through_hydra(tmp_path):
    proc = subprocess.run([sys.executable, str(REPO / "sample.py"), f"image={tmp_path / 'none.png'}",
                           "prompt=x", "object=[1,1]", "target=[2,2]", "gripper=[3,3]", "scene=depth",
                           f"out_dir={tmp_path / 'o'}"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1].startswith("error: image: no such file")
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()

"""The planning demo CLI and the planning figures."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.io import read_image
from md3d.planning import Plan
from md3d.planning.demo import main
from md3d.viz.planning import plot_motion_3d, plot_speeds


def test_demo_writes_figures_and_plan(tmp_path, capsys):
    out = tmp_path / "demo"
    main([f"out={out}", "grid=24", "seed=1", "frames=25"])
    assert capsys.readouterr().out.strip().splitlines()[-1] == str(out)
    assert sorted(p.name for p in out.iterdir()) == [".md3d-output.json", "plan.npz", "plan_3d.png", "velocity.png"]
    plan = Plan.load(out / "plan.npz")
    assert plan.gripper_xyz.shape == (25, 3)
    for name in ("plan_3d.png", "velocity.png"):
        image = read_image(out / name)
        assert image.ndim == 3 and image.shape[0] > 200 and image.std() > 5
    assert not [p for p in tmp_path.iterdir() if p.name != "demo"]  # no temporary leftovers


def test_demo_refuses_an_existing_folder_and_bad_grid(tmp_path, capsys):
    (tmp_path / "taken").mkdir()
    with pytest.raises(SystemExit) as exc:
        main([f"out={tmp_path / 'taken'}"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main([f"out={tmp_path / 'new'}", "grid=4"])
    assert exc.value.code == 2 and "error: grid:" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["--grid", "24"])  # one style for every tool: key=value
    assert exc.value.code == 2 and "key=value" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()


def test_demo_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0 and "seed=0" in capsys.readouterr().out


def test_figures_without_a_plan(tabletop, tmp_path):
    track = np.linspace(tabletop.start, tabletop.place, 10)
    plot_motion_3d(tmp_path / "a.png", tabletop.grid, track, track + 0.01)
    plot_speeds(tmp_path / "b.png", track)
    assert read_image(tmp_path / "a.png").shape[-1] == 3 and read_image(tmp_path / "b.png").shape[-1] == 3

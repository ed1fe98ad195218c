"""evaluate.py end to end: reference shards plus generated videos shifted by k pixels -> TrajError ~= k."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from md3d.io import write_video

from .disc_world import make_episode, shift_after_first

ROOT = Path(__file__).resolve().parents[2]


def _evaluate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "evaluate.py"), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)


@pytest.mark.slow
def test_evaluate_end_to_end_on_shifted_videos(tmp_path):
    from md3d.data.episodes import shards

    num_frames, k = 8, 3
    eps = [make_episode(f"disc-{i}", num_frames=num_frames, seed=i) for i in range(3)]
    shards.write_shards(eps, tmp_path / "ref", split="test")
    shifted, same = tmp_path / "shifted", tmp_path / "same"
    for ep in eps:
        write_video(shifted / f"{ep.key}.mp4", shift_after_first(ep.frames, k))
        write_video(same / ep.key / "video.mp4", ep.frames)
    out = tmp_path / "eval"
    proc = _evaluate(f"generated={{shifted: {shifted}, same: {same}}}", f"reference={tmp_path / 'ref'}",
                     f"out_dir={out}", "progress=false")
    assert proc.returncode == 0, proc.stderr
    assert str(out) in proc.stdout
    rows = {r["method"]: r for r in json.loads((out / "results.json").read_text())["results"]}
    assert set(rows) == {"reference (tracker floor)", "shifted", "same"}
    assert rows["shifted"]["episodes"] == 3
    assert rows["shifted"]["traj_error_robot"] == pytest.approx(k * (num_frames - 1) / num_frames, abs=0.3)
    assert rows["shifted"]["traj_error_object"] == pytest.approx(k * (num_frames - 1) / num_frames, abs=0.5)
    assert rows["same"]["traj_error_robot"] < 0.3 and rows["same"]["ssim"] > 0.95
    assert rows["shifted"]["psnr"] < rows["same"]["psnr"]
    assert rows["shifted"]["fvd"] is None
    md = (out / "results.md").read_text()
    assert "FVD skipped" in md and "| shifted |" in md
    assert (out / "per_frame.png").stat().st_size > 1000 and (out / "results.csv").is_file()


def test_evaluate_bad_input_is_one_line(tmp_path):
    proc = _evaluate(f"generated={tmp_path / 'nope'}", f"reference={tmp_path}", f"out_dir={tmp_path / 'o'}")
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error:")
    assert not (tmp_path / "o").exists()

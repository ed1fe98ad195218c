"""curate.py end to end, curation determinism (any worker count), ensure_synthetic_shards."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from md3d.data.curation.runner import curate, split_of
from md3d.data.episodes.shards import read_episodes, read_manifest
from md3d.data.synthetic.world import SyntheticSource, ensure_synthetic_shards

ROOT = Path(__file__).resolve().parents[2]
WORLD = {"image_size": 64, "num_frames": 8, "nthreads": 1}
LABELS = ("gripper", "object", "closed", "mask", "K")


def _labels(out: Path) -> dict:
    return {e.key: e for e in read_episodes(out, decode_frames=False)}


@pytest.mark.slow
def test_curate_cli_end_to_end(tmp_path):
    out = tmp_path / "shards"
    cmd = [sys.executable, "curate.py", "source=synthetic", "num_episodes=3", "seed=5", f"out_dir={out}",
           "val_fraction=0.34", "source.world.image_size=[64,64]", "source.world.num_frames=8",
           "source.world.nthreads=1", f"hydra.run.dir={tmp_path / 'hydra'}"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    man = read_manifest(out)
    assert man["counts"] == {"train": 2, "val": 1}
    assert man["generator"]["source"]["seed"] == 5 and man["generator"]["source"]["world"]["num_frames"] == 8
    assert "train" in res.stderr and "episodes" in res.stderr  # the summary table
    eps = list(read_episodes(out))
    assert sorted(e.key for e in eps) == [f"synthetic-5_00000{i}" for i in range(3)]
    assert all(e.frames.shape == (8, 64, 64, 3) for e in eps)
    # Same seed, same episodes: the in-process API reproduces the CLI's labels bit for bit.
    again = curate(SyntheticSource(3, 5, WORLD), tmp_path / "api", val_fraction=0.34, progress=False)
    assert again["splits"]["train"]["keys"] == man["splits"]["train"]["keys"]
    a, b = _labels(out), _labels(tmp_path / "api")
    for k in a:
        assert all(np.array_equal(getattr(a[k], n), getattr(b[k], n)) for n in LABELS) and a[k].meta == b[k].meta


@pytest.mark.slow
def test_curate_cli_reports_bad_input(tmp_path):
    res = subprocess.run([sys.executable, "curate.py", "num_episodes=0", f"out_dir={tmp_path / 'shards'}",
                          f"hydra.run.dir={tmp_path / 'hydra'}"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2 and "num_episodes" in res.stderr and "Traceback" not in res.stderr
    res = subprocess.run([sys.executable, "curate.py", f"hydra.run.dir={tmp_path / 'hydra'}"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "out_dir" in res.stderr


@pytest.mark.multiprocess
def test_parallel_curation_matches_serial(tmp_path):
    src = SyntheticSource(3, 2, WORLD)
    serial = curate(src, tmp_path / "s", val_fraction=0.0, progress=False)
    parallel = curate(src, tmp_path / "p", val_fraction=0.0, progress=False, workers=2)
    assert serial["splits"]["train"]["keys"] == parallel["splits"]["train"]["keys"]
    a, b = _labels(tmp_path / "s"), _labels(tmp_path / "p")
    assert all(np.array_equal(a[k].gripper, b[k].gripper) for k in a)


def test_split_of_is_exact():
    assert [split_of(i, 0.25) for i in range(8)].count("val") == 2
    assert all(split_of(i, 0.0) == "train" for i in range(10))


def test_ensure_synthetic_shards(tmp_path):
    out = tmp_path / "syn"
    assert ensure_synthetic_shards(out, num_episodes=2, seed=1, resolution=64, num_frames=8, val_fraction=0.5) == out
    man = read_manifest(out)
    assert man["counts"] == {"train": 1, "val": 1}
    stamp = (out / "manifest.json").stat().st_mtime_ns
    ensure_synthetic_shards(out, num_episodes=2, seed=1, resolution=64, num_frames=8, val_fraction=0.5)
    assert (out / "manifest.json").stat().st_mtime_ns == stamp  # present: not regenerated
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]

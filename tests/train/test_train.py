"""train.py end to end on tiny backbones and a small synthetic shard set: outputs, resume, multirun."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """Subprocess environment: the smoke shard set goes to a per-session cache folder."""
    e = dict(os.environ)
    e["MD3D_CACHE"] = str(tmp_path_factory.mktemp("md3d_cache"))
    e["OMP_NUM_THREADS"] = "1"
    e["WANDB_MODE"] = "offline"
    e["WANDB_SILENT"] = "true"
    return e


def _train(args: list[str], env: dict, multirun: bool = False) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "train.py", *(["-m"] if multirun else []), *args]
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    return res


def _losses(run_dir: Path) -> dict[int, float]:
    with open(run_dir / "csv" / "metrics.csv") as fh:
        return {int(r["step"]): float(r["train/loss"]) for r in csv.DictReader(fh) if r.get("train/loss")}


@pytest.mark.parametrize(("experiment", "denoiser", "cls"), [
    ("smoke_svd", "unet", "UNetSpatioTemporalConditionModel"),
    ("smoke_cogvideox", "transformer", "CogVideoXTransformer3DModel"),
])
def test_smoke_experiment_leaves_checkpoint_and_export(experiment, denoiser, cls, env, tmp_path):
    import diffusers

    run = tmp_path / "run"
    _train([f"experiment={experiment}", f"hydra.run.dir={run}"], env)
    last = run / "checkpoints" / "last.ckpt"
    assert last.is_file() and (run / "export" / "md3d.json").is_file()
    assert list((run / "val_videos").glob("*.mp4"))
    # the export holds the trained weights, in the plain diffusers class
    model = getattr(diffusers, cls).from_pretrained(run / "export" / denoiser)
    ckpt = torch.load(last, map_location="cpu", weights_only=True)
    trained = {k.split(".", 1)[1]: v for k, v in ckpt["state_dict"].items() if k.startswith(denoiser + ".")}
    assert trained
    sd = model.state_dict()
    for k, v in trained.items():
        torch.testing.assert_close(sd[k], v)


def test_resume_gives_the_same_next_loss(env, tmp_path):
    common = ["experiment=smoke_svd", "trainer.max_steps=4", "data.generate.num_episodes=6"]
    full, part = tmp_path / "full", tmp_path / "part"
    _train([*common, f"hydra.run.dir={full}"], env)
    _train([*common, "trainer.max_steps=2", f"hydra.run.dir={part}"], env)
    ckpt = part / "checkpoints" / "last.ckpt"
    _train([*common, f"hydra.run.dir={part}", f"ckpt_path={ckpt}"], env)
    a, b = _losses(full), _losses(part)
    assert set(a) == {0, 1, 2, 3} and {2, 3} <= set(b)
    for step in (2, 3):
        assert b[step] == pytest.approx(a[step], rel=1e-5, abs=1e-7)


def test_multirun_runs_separate_jobs(env, tmp_path):
    sweep = tmp_path / "sweep"
    _train(["experiment=smoke_svd", "trainer.max_steps=2", "logger=wandb", "backbone.train.lr=1e-3,2e-3",
            f"hydra.sweep.dir={sweep}"], env, multirun=True)
    jobs = sorted(p for p in sweep.iterdir() if p.is_dir() and p.name.isdigit())
    assert [p.name for p in jobs] == ["0", "1"]
    runs = set()
    for job in jobs:
        assert (job / "export" / "md3d.json").is_file() and (job / "checkpoints" / "last.ckpt").is_file()
        offline = list((job / "wandb").glob("offline-run-*"))
        assert len(offline) == 1
        runs.add(offline[0].name)
    assert len(runs) == 2


def test_bad_checkpoint_path_is_one_line_error(env, tmp_path):
    res = subprocess.run([sys.executable, "train.py", "experiment=smoke_svd", f"hydra.run.dir={tmp_path}",
                          f"ckpt_path={tmp_path / 'missing.ckpt'}"], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1].startswith("error: ckpt_path")

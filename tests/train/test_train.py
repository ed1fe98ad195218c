"""train.py end to end on tiny backbones and a small synthetic shard set: outputs, resume, multirun."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.slow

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
    res = _train([f"experiment={experiment}", f"hydra.run.dir={run}"], env)
    bars = res.stdout + res.stderr
    assert "4/4" in bars and "/-2" not in bars  # the bar shows the step budget (max_steps=4)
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
    _sample_and_evaluate(run / "export", env, tmp_path, evaluate=experiment == "smoke_svd")


def _sample_and_evaluate(export: Path, env: dict, tmp_path: Path, evaluate: bool) -> None:
    """The export is all sampling needs: `sample.py ckpt=DIR` (no backbone, frames, size or fps repeated) gives
    the export's frame count and size; then eval.generate + evaluate.py on the held-out smoke episodes."""
    import json

    from md3d.io import read_video

    meta = json.loads((export / "md3d.json").read_text())["config"]
    res = subprocess.run([sys.executable, "sample.py", f"ckpt={export}", f"out_dir={tmp_path / 'sample'}",
                          "num_inference_steps=1"], cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = Path(res.stdout.strip().splitlines()[-1])
    video = read_video(out / "video.mp4")
    assert video.shape == (meta["num_frames"], meta["height"], meta["width"], 3)
    sample_meta = json.loads((out / "meta.json").read_text())
    assert sample_meta["estimators"]["weights"] == str(export) and sample_meta["warnings"] == []
    assert "warning:" not in res.stderr
    if not evaluate:
        return
    reference = Path(env["MD3D_CACHE"]) / "synthetic_smoke_32x9"
    gen = subprocess.run([sys.executable, "-m", "md3d.eval.generate", f"ckpt={export}", f"reference={reference}",
                          f"out_dir={tmp_path / 'gen'}", "max_episodes=2", "num_inference_steps=1"], cwd=REPO,
                         env=env, capture_output=True, text=True, timeout=300)
    assert gen.returncode == 0, gen.stderr[-3000:]
    ev = subprocess.run([sys.executable, "evaluate.py", f"generated={tmp_path / 'gen'}", f"reference={reference}",
                         f"out_dir={tmp_path / 'eval'}", "max_episodes=2"], cwd=REPO, env=env, capture_output=True,
                        text=True, timeout=300)
    assert ev.returncode == 0, ev.stderr[-3000:]
    assert (tmp_path / "eval" / "results.csv").is_file()


def test_resume_gives_the_same_next_loss_and_ema(env, tmp_path):
    """A checkpoint every step (ModelCheckpoint saves mid-epoch, before the module's own batch-end hook):
    the resumed run's losses and EMA are those of the uninterrupted run."""
    common = ["experiment=smoke_svd", "trainer.max_steps=4", "data.generate.num_episodes=6",
              "backbone.train.ema_decay=0.9", "callbacks.checkpoint.every_n_train_steps=1"]
    full, part = tmp_path / "full", tmp_path / "part"
    _train([*common, f"hydra.run.dir={full}"], env)
    _train([*common, "trainer.max_steps=2", f"hydra.run.dir={part}"], env)
    ckpt = part / "checkpoints" / "last.ckpt"
    _train([*common, f"hydra.run.dir={part}", f"ckpt_path={ckpt}"], env)
    a, b = _losses(full), _losses(part)
    assert set(a) == {0, 1, 2, 3} and {2, 3} <= set(b)
    for step in (2, 3):
        assert b[step] == pytest.approx(a[step], rel=1e-5, abs=1e-7)
    ema = [torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True) for run in (full, part)]
    assert ema[0]["md3d_ema_step"] == ema[1]["md3d_ema_step"] == 4
    for name, value in ema[0]["md3d_ema"].items():
        torch.testing.assert_close(ema[1]["md3d_ema"][name], value, rtol=1e-5, atol=1e-7)


def test_a_run_resumed_with_other_checkpoint_settings_keeps_last_ckpt_the_newest(env, tmp_path):
    """ModelCheckpoint restores its state only when its settings are the same; otherwise it found the earlier
    run's last.ckpt and wrote last-v1.ckpt beside it, and the next resume (from last.ckpt) went back in time."""
    common = ["experiment=smoke_svd", "data.generate.num_episodes=6", f"hydra.run.dir={tmp_path / 'run'}"]
    ckpts = tmp_path / "run" / "checkpoints"
    _train([*common, "trainer.max_steps=2", "callbacks.checkpoint.every_n_train_steps=1"], env)
    _train([*common, "trainer.max_steps=4", "callbacks.checkpoint.every_n_train_steps=3",
            f"ckpt_path={ckpts / 'last.ckpt'}"], env)
    assert not list(ckpts.glob("last-v*.ckpt"))
    assert torch.load(ckpts / "last.ckpt", map_location="cpu", weights_only=True)["global_step"] == 4


def test_multirun_runs_separate_jobs(env, tmp_path):
    sweep = tmp_path / "sweep"
    res = _train(["experiment=smoke_svd", "trainer.max_steps=2", "logger=wandb", "backbone.train.lr=1e-3,2e-3",
                  f"hydra.sweep.dir={sweep}"], env, multirun=True)
    with open(sweep / "summary.csv") as fh:  # one row per sweep point with its final metrics (md3d.utils.sweep)
        rows = list(csv.DictReader(fh))
    assert [float(r["backbone.train.lr"]) for r in rows] == [1e-3, 2e-3]
    assert all(r["global_step"] == "2" and float(r["train/loss"]) > 0 for r in rows)
    assert "sweep summary" in res.stdout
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


def test_progress_bar_off_prints_step_lines_and_no_lightning_noise(env, tmp_path):
    """trainer.enable_progress_bar=false (cluster logs): no bar, one line per log_every_n_steps (1 here), and
    neither Lightning's eval-mode warning nor its logger tip."""
    res = _train(["experiment=smoke_svd", "trainer.max_steps=2", "trainer.enable_progress_bar=false",
                  f"hydra.run.dir={tmp_path / 'run'}"], env)
    out = res.stdout + res.stderr
    assert "train: step 1/2" in out and "train: step 2/2" in out and "train/loss=" in out
    assert "steps:" not in out and "Training:" not in out  # neither md3d's step bar nor Lightning's
    assert "in eval mode" not in out and "Tip:" not in out


def test_data_follows_the_backbone_and_missing_weights_are_one_line(env, tmp_path):
    """The base config sizes the data by the backbone, so a real backbone gets as far as its weights."""
    res = subprocess.run([sys.executable, "train.py", "backbone=cogvideox", f"hydra.run.dir={tmp_path / 'run'}"],
                         cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len([ln for ln in lines if ln.startswith("error:")]) == 1
    assert lines[-1].startswith("error: backbone.pretrained is not set") and "backbone.pretrained=" in lines[-1]

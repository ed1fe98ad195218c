"""The data promises against overwrite, symlinks, a second process, bad job ids, limits and odd images."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from md3d.errors import InputError, OutputError
from md3d.utils.atomic import MARKER, atomic_dir, prepare_out_dir, read_marker

from ..pipeline.sample_helpers import REPO, compose_cfg


# ------------------------------------------------------------------------------------- overwrite
def _finished(out):
    with atomic_dir(out, kind="sample") as tmp:
        (tmp / "video.mp4").write_text("v")
        (tmp / "plots").mkdir()
        (tmp / "plots" / "a.png").write_text("p")
    return out


def test_the_marker_lists_what_md3d_wrote(tmp_path):
    out = _finished(tmp_path / "out")
    assert read_marker(out)["files"] == ["plots", "plots/a.png", "video.mp4"]


@pytest.mark.parametrize("mine", ["notes.txt", "mine/", "plots/mine.png"])
def test_overwrite_deletes_only_what_md3d_wrote(tmp_path, mine):
    out = _finished(tmp_path / "out")
    target = out / mine.rstrip("/")
    if mine.endswith("/"):
        target.mkdir()
        (target / "data.csv").write_text("1,2")
    else:
        target.write_text("years of work")
    shown = mine.split("/")[0] + ("/" if "/" in mine else "")
    with pytest.raises(OutputError, match=f"did not write.*{shown}"):
        prepare_out_dir(out, "sample", overwrite=True)
    with pytest.raises(OutputError, match="did not write"), atomic_dir(out, kind="sample"):
        pass
    assert target.exists() and (out / "video.mp4").exists()
    assert prepare_out_dir(out, "sample", resume=True) == out  # a continued folder may hold the user's files


def test_an_output_without_a_file_list_is_not_replaced(tmp_path):
    out = _finished(tmp_path / "out")
    marker = json.loads((out / MARKER).read_text())
    marker.pop("files")
    (out / MARKER).write_text(json.dumps(marker))
    with pytest.raises(OutputError, match="no list of its files"):
        prepare_out_dir(out, "sample", overwrite=True)
    assert (out / "video.mp4").exists()


# ------------------------------------------------------------------------------------- symlinks
def test_out_dir_symlink_is_written_through(tmp_path):
    target = tmp_path / "target"
    target.mkdir()
    link = tmp_path / "link"
    link.symlink_to(target, target_is_directory=True)
    assert prepare_out_dir(link, "sample") == target
    _finished(link)
    assert link.is_symlink() and (target / "video.mp4").is_file() and read_marker(target)["kind"] == "sample"
    (target / "notes.txt").write_text("mine")  # the user's file behind the link is protected the same way
    with pytest.raises(OutputError, match="notes.txt"):
        prepare_out_dir(link, "sample", overwrite=True)
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "new_place")
    _finished(dangling)
    assert (tmp_path / "new_place" / "video.mp4").is_file() and dangling.is_symlink()


# ------------------------------------------------------------------------------------- one process per output
HOLD = """import sys, time
from md3d.utils.lock import output_lock
with output_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(60)
"""


def _holder(out):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_process_is_refused_and_a_dead_ones_lock_is_cleared(tmp_path):
    from md3d.utils.lock import lock_path, output_lock

    out = tmp_path / "out"
    proc = _holder(out)
    try:
        with pytest.raises(OutputError, match=f"in use by pid {proc.pid}"), output_lock(out):
            pass
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert lock_path(out).exists()  # what the killed process left: not locked any more
    with output_lock(out) as lock:
        assert json.loads(lock.read_text())["pid"] == os.getpid()
        with pytest.raises(OutputError, match="in use"), output_lock(out):  # the same process, another run
            pass
    assert not lock_path(out).exists()
    with output_lock(out, tag="-00000-of-00002"), output_lock(out, tag="-00001-of-00002"):
        pass  # two slices of one batch run side by side


def test_training_takes_the_lock_only_in_the_launching_process(monkeypatch):
    from md3d.utils.launch import is_launching_process as launching_process

    for var in ("LOCAL_RANK", "RANK", "SLURM_PROCID"):
        monkeypatch.delenv(var, raising=False)
    assert launching_process()
    monkeypatch.setenv("SLURM_PROCID", "0")  # a one-task SLURM job: Lightning launches the workers
    assert launching_process()
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert not launching_process()
    monkeypatch.setenv("LOCAL_RANK", "0")
    monkeypatch.setenv("RANK", "4")  # local rank 0 of another node
    assert not launching_process()


def test_resumable_checkpoint_points_at_one_that_exists(tmp_path):
    from md3d.models.checkpointing import resumable_checkpoint

    assert resumable_checkpoint(tmp_path) is None
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "step0000002.ckpt").write_text("x")
    (tmp_path / "checkpoints" / ".last.p1h0.tmp.ckpt").write_text("x")
    assert resumable_checkpoint(tmp_path).name == "step0000002.ckpt"
    (tmp_path / "checkpoints" / "last.ckpt").write_text("x")
    assert resumable_checkpoint(tmp_path).name == "last.ckpt"


# ------------------------------------------------------------------------------------- job ids
def test_job_ids_must_be_safe_unique_folder_names():
    from md3d.pipeline.batch import job_names

    jobs = [{"id": ""}, {"id": "a/b"}, {"id": ".."}, {"id": "ok"}, {"id": "dup"}, {"id": "dup"}, {}, {"id": 7},
            {"id": "x" * 101}, {"id": True}, {"id": "00006"}]
    named = job_names(jobs)
    good = [n for n, _ in named if n is not None]
    assert good == ["ok", "7"]
    reasons = [why for _, why in named]
    assert "not a job id" in reasons[0] and "not a job id" in reasons[1] and "not a job id" in reasons[2]
    assert "more than one job" in reasons[4] and "more than one job" in reasons[5]
    assert "more than one job" in reasons[6] and "more than one job" in reasons[10]  # "00006" is line 7's default


# ------------------------------------------------------------------------------------- limits, trajectories
def test_limits_hold_for_a_jobs_line(tmp_path):
    from md3d.pipeline.batch import job_config
    from md3d.pipeline.inputs import inputs_from_config

    cfg = job_config(compose_cfg("limits.max_frames=50"), {"image": "a.png", "num_frames": 200000, "_line": 1}, tmp_path)
    with pytest.raises(InputError, match="limits.max_frames"):
        inputs_from_config(cfg)
    with pytest.raises(InputError, match="limits.max_frames"):
        inputs_from_config(compose_cfg("backbone.num_frames=5000"))


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize("suffix", [".npy", ".json", ".csv"])
def test_nan_or_inf_in_a_trajectory_file_is_refused_on_reading(tmp_path, bad, suffix):
    from md3d.pipeline.inputs import check_sample_settings

    points = np.array([[0.0, 0.0, 0.5], [0.1, bad, 0.5], [0.2, 0.0, 0.5]])
    path = tmp_path / f"traj{suffix}"
    if suffix == ".npy":
        np.save(path, points)
    elif suffix == ".csv":
        np.savetxt(path, points, delimiter=",")
    else:
        path.write_text(json.dumps({"gripper": [[float(v) for v in r] for r in points]}).replace("Infinity", "1e999"))
    with pytest.raises(InputError, match="NaN or infinite"):
        check_sample_settings(compose_cfg(f"trajectory={path}"))


# ------------------------------------------------------------------------------------- images
def test_16_bit_and_float_greyscale_are_scaled_not_clipped(tmp_path):
    from PIL import Image

    from md3d.io import read_image

    ramp = np.linspace(0, 65535, 64 * 32).reshape(32, 64).astype(np.uint16)
    Image.fromarray(ramp).save(tmp_path / "grey16.png")
    rgb = read_image(tmp_path / "grey16.png")
    assert rgb.shape == (32, 64, 3) and rgb.dtype == np.uint8
    assert rgb[0, 0, 0] == 0 and rgb[-1, -1, 0] == 255 and 100 < rgb[16, 32, 0] < 155  # a ramp, not all white
    np.testing.assert_array_equal(rgb[..., 0], np.round(ramp / 257.0).astype(np.uint8))
    Image.fromarray((ramp / 65535.0).astype(np.float32)).save(tmp_path / "float.tiff")
    np.testing.assert_allclose(read_image(tmp_path / "float.tiff")[..., 1], rgb[..., 1], atol=1)
    Image.fromarray((ramp / 100.0).astype(np.float32)).save(tmp_path / "metres.tiff")  # e.g. a depth map
    with pytest.raises(InputError, match=r"outside \[0, 1\]"):
        read_image(tmp_path / "metres.tiff")


def test_jpeg_exif_orientation_is_applied(tmp_path):
    from PIL import Image

    from md3d.io import read_image

    img = np.zeros((20, 40, 3), np.uint8)
    img[:, :20] = 255  # left half white, as stored
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90 CW to view": a phone held upright
    Image.fromarray(img).save(tmp_path / "phone.jpg", exif=exif, quality=95)
    rgb = read_image(tmp_path / "phone.jpg")
    assert rgb.shape == (40, 20, 3)  # upright
    assert rgb[:20].mean() > 200 and rgb[20:].mean() < 50  # the stored left half is now on top


# ------------------------------------------------------------------------------------- signals
def test_sigterm_is_reported_like_ctrl_c(capsys):
    from md3d.utils.cli import interrupt_on_sigterm, reports_errors

    def run() -> None:
        with interrupt_on_sigterm():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)

    previous = signal.getsignal(signal.SIGTERM)
    with pytest.raises(SystemExit) as exit_info:
        reports_errors(run)()
    assert exit_info.value.code == 143 and capsys.readouterr().err.startswith("error: terminated")
    assert signal.getsignal(signal.SIGTERM) is previous  # put back after the block


@pytest.mark.parametrize("made", ["mkdtemp", "mkstemp"])
def test_a_sigterm_the_moment_a_temp_is_made_leaves_nothing(made, tmp_path, monkeypatch):
    """The signal lands right after the temp folder or file exists and before anything else runs (the window
    the fault matrix's "sample SIGTERM mid-run" can hit under load): it is held until the cleanup is armed."""
    import tempfile

    from md3d.utils.atomic import atomic_path
    from md3d.utils.cli import Terminated, interrupt_on_sigterm

    original = getattr(tempfile, made)

    def make_then_signal(*args, **kwargs):
        made_path = original(*args, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)
        return made_path

    monkeypatch.setattr(tempfile, made, make_then_signal)
    writer = atomic_dir(tmp_path / "out") if made == "mkdtemp" else atomic_path(tmp_path / "out.txt")
    with pytest.raises(Terminated), interrupt_on_sigterm(), writer:
        time.sleep(5)  # never reached unhandled: the held signal arrives as the block starts
    assert list(tmp_path.iterdir()) == []

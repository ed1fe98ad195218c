"""The shared out_dir policy (md3d.utils.atomic): never replace what md3d did not make; temps beside; stale cleanup."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

import pytest

from md3d.errors import OutputError
from md3d.utils import atomic
from md3d.utils.atomic import (
    MARKER,
    atomic_dir,
    atomic_path,
    clean_stale,
    prepare_out_dir,
    read_marker,
    write_text_atomic,
)


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_atomic_dir_refuses_a_folder_with_user_files_and_a_file(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years")
    with pytest.raises(OutputError, match="did not write"), atomic_dir(mine, kind="sample"):
        pass
    assert os.listdir(mine) == ["thesis.tex"]
    f = tmp_path / "file"
    f.write_text("keep")
    with pytest.raises(OutputError, match="existing file"), atomic_dir(f, kind="sample"):
        pass
    assert f.read_text() == "keep" and sorted(os.listdir(tmp_path)) == ["file", "mine"]


def test_atomic_dir_replaces_only_its_own_kind(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out, kind="sample") as tmp:
        (tmp / "a.txt").write_text("1")
    assert read_marker(out)["kind"] == "sample" and (out / "a.txt").read_text() == "1"
    with atomic_dir(out, kind="sample") as tmp:
        (tmp / "b.txt").write_text("2")
    assert sorted(os.listdir(out)) == sorted([MARKER, "b.txt"])
    with pytest.raises(OutputError, match="md3d sample output, not a shards"), atomic_dir(out, kind="shards"):
        pass
    with pytest.raises(OutputError, match="overwrite=true"):
        prepare_out_dir(out, "sample")
    assert prepare_out_dir(out, "sample", overwrite=True) == out
    assert prepare_out_dir(out, "sample", resume=True) == out
    assert [p.name for p in tmp_path.iterdir()] == ["out"]  # no temp or backup left beside it


def test_failed_work_leaves_the_old_output_and_no_temp(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out, kind="sample") as tmp:
        (tmp / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), atomic_dir(out, kind="sample") as tmp:
        (tmp / "new.txt").write_text("new")
        raise RuntimeError("killed")
    assert (out / "old.txt").read_text() == "old" and not (out / "new.txt").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_user_files_appearing_during_the_work_are_kept(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(OutputError, match="kept in"), atomic_dir(out, kind="sample") as tmp:
        out.mkdir()
        (out / "theirs.txt").write_text("theirs")
        (tmp / "ours.txt").write_text("ours")
    assert os.listdir(out) == ["theirs.txt"]
    kept = [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]
    assert len(kept) == 1 and (kept[0] / "ours.txt").read_text() == "ours"


def test_temp_files_are_beside_the_final_path_not_in_tmpdir(tmp_path, monkeypatch):
    elsewhere = tmp_path / "tmpdir"
    elsewhere.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(elsewhere))
    final = tmp_path / "run" / "last.ckpt"
    with atomic_path(final) as tmp:
        assert tmp.parent == final.parent and tmp.name.endswith(".tmp.ckpt")
        tmp.write_bytes(b"x")
    assert final.read_bytes() == b"x" and not list(elsewhere.iterdir())


def test_stale_temps_of_dead_processes_are_removed_live_and_foreign_kept(tmp_path):
    dead, host = _dead_pid(), atomic._host()
    stale_dir = tmp_path / f".out.p{dead}h{host}.abc.partial"
    stale_dir.mkdir()
    (stale_dir / MARKER).write_text(json.dumps({"kind": "sample"}))
    stale_file = tmp_path / f".last.p{dead}h{host}.xyz.tmp.ckpt"
    stale_file.write_bytes(b"half")
    live = tmp_path / f".out.p{os.getpid()}h{host}.def.partial"
    live.mkdir()
    other_host = tmp_path / f".out.p{dead}h{'0' * 8 if host != '0' * 8 else '1' * 8}.ghi.partial"
    other_host.mkdir()
    unmarked = tmp_path / f".out.p{dead}h{host}.jkl.partial"
    unmarked.mkdir()
    (unmarked / "user.txt").write_text("?")
    removed = clean_stale(tmp_path)
    assert sorted(p.name for p in removed) == sorted([stale_dir.name, stale_file.name])
    assert live.is_dir() and other_host.is_dir() and unmarked.is_dir()


def test_an_interrupted_swap_is_restored(tmp_path):
    dead, host = _dead_pid(), atomic._host()
    backup = tmp_path / f".out.p{dead}h{host}.abc.old"
    backup.mkdir()
    write_text_atomic(backup / "result.txt", "the old output")
    clean_stale(tmp_path)
    assert (tmp_path / "out" / "result.txt").read_text() == "the old output" and not backup.exists()


def test_out_dir_under_a_file_is_one_output_error(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="is a file"):
        prepare_out_dir(tmp_path / "f" / "out", "sample")
    assert (tmp_path / "f").read_text() == "x"


def test_batch_job_hash_marks_an_edited_line_as_not_done(tmp_path):
    from md3d.pipeline.batch import finished_with, job_hash, record_job_hash

    job = {"id": "a", "image": "x.png", "prompt": "put it there", "_line": 1}
    folder = tmp_path / "a"
    folder.mkdir()
    (folder / "done.json").write_text(json.dumps({"seed": 0}))
    assert not finished_with(folder, job_hash(job))  # finished before hashes were recorded: redone once
    record_job_hash(folder, job_hash(job))
    assert finished_with(folder, job_hash({**job, "_line": 7}))  # moving the line does not matter
    assert finished_with(folder, job_hash(dict(reversed(list(job.items())))))  # nor key order
    assert not finished_with(folder, job_hash({**job, "prompt": "lift it"}))
    assert json.loads((folder / "done.json").read_text())["seed"] == 0

"""Values from a jobs file, an export, a shard or an app client are data, never code (md3d.utils.trust).

Every payload would create a marker file if it reached an instantiate (the first test shows it does when
built directly); each test asserts the refusal and that the marker does not exist.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import pytest

from md3d.errors import CheckpointError, DataError, InputError
from md3d.utils.registry import names

from ..pipeline.sample_helpers import REPO, compose_cfg

GROUPS = ("scene", "segmenter", "planner", "velocity", "backbone")  # what a jobs line or the app can reach


def payload(marker: Path) -> dict:
    """A config that runs `touch marker` when instantiated."""
    return {"_target_": "os.system", "command": f"touch {marker}"}


def test_the_payload_is_live_when_built_directly(tmp_path):
    from md3d.perception.pointmap import build

    marker = tmp_path / "PWNED"
    build(payload(marker), "scene")
    assert marker.exists()  # so its absence below means the value never reached an instantiate


# ------------------------------------------------------------------------------------- jobs file
def _jobs(tmp_path: Path, job: dict) -> Path:
    jobs = tmp_path / "jobs.jsonl"
    jobs.write_text(json.dumps({"id": "rce", "image": "rgb.png", "prompt": "put it there", "object": [1, 2],
                                "target": [3, 4], "gripper": [5, 6], **job}) + "\n")
    return jobs


def _batch_refused(tmp_path: Path, job: dict, capsys, needle: str) -> None:
    from md3d.pipeline.cli import main

    jobs = _jobs(tmp_path, job)
    with pytest.raises(SystemExit) as exit_info:
        main(compose_cfg(f"batch={jobs}", f"out_dir={tmp_path / 'out'}"))
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and err[-1].startswith("error:") and needle in err[-1], err
    assert not (tmp_path / "out" / "jobs").exists()


JOB_INJECTIONS = {  # where in a jobs line the payload sits
    "scene": lambda evil: {"scene": evil},
    "scene with a preset name": lambda evil: {"scene": {"name": "depth", **evil}},
    "the line itself": lambda evil: evil,
    "a click": lambda evil: {"object": evil},
    "the seed": lambda evil: {"seed": evil},
    "the id": lambda evil: {"id": evil},
    "nested in a list": lambda evil: {"box": [1, 2, evil, 4]},
}


@pytest.mark.parametrize("where", list(JOB_INJECTIONS))
def test_jobs_line_target_anywhere_is_refused_before_any_work(tmp_path, capsys, where):
    marker = tmp_path / "PWNED"
    _batch_refused(tmp_path, JOB_INJECTIONS[where](payload(marker)), capsys, "_target_")
    assert not marker.exists()


@pytest.mark.parametrize("scene", ["md3d.perception.sources.DepthSource", "os.system", "../../evil", "/tmp/x.yaml",
                                   {"name": "os.system"}, {"name": "depth", "command": "touch x"}])
def test_jobs_line_scene_is_a_registry_name(tmp_path, scene):
    from md3d.pipeline.batch import job_config, read_jobs

    jobs = _jobs(tmp_path, {"scene": scene})
    job = read_jobs(jobs)[0]
    with pytest.raises(InputError, match="scene"):
        job_config(compose_cfg(), job, tmp_path)


@pytest.mark.parametrize("text", ['{"image": "a.png", "prompt": "${oc.env:HOME}"}', '{"image": "a.png", "hydra": 1}',
                                  '{"image": "a.png", "segmenter": "sam"}', '{"image": "a.png", "~scene": 1}',
                                  '{"image": "a.png", "scene.depth": "d.npy"}'])
def test_jobs_line_interpolations_and_unknown_keys_are_refused(tmp_path, text):
    from md3d.pipeline.batch import read_jobs

    jobs = tmp_path / "jobs.jsonl"
    jobs.write_text(text + "\n")
    with pytest.raises(InputError, match="line 1"):
        read_jobs(jobs)


def test_every_scene_preset_is_a_name_a_job_may_give(tmp_path):
    from md3d.pipeline.batch import job_config

    for name in names("scene"):
        cfg = job_config(compose_cfg(), {"image": "a.png", "scene": name, "_line": 1}, tmp_path)
        assert cfg.perception.scene["_target_"].startswith("md3d.perception.sources.")


# ------------------------------------------------------------------------------------- the app's fields
def _choices(**kw):
    from md3d.app.session import demo_choices

    _, choices = demo_choices()
    return dataclasses.replace(choices, **kw)


def _app_refused(tmp_path: Path, match: str, **kw) -> None:
    from md3d.app.session import AppSession

    with pytest.raises(InputError, match=match):
        AppSession(tmp_path / "runs").config(_choices(**kw), tmp_path / "out")


@pytest.mark.parametrize("group", GROUPS + ("grid", "limits"))
def test_app_more_settings_target_through_every_group(tmp_path, group):
    marker = tmp_path / "PWNED"
    for extra in (f"{group}._target_=os.system {group}.command='touch {marker}'",
                  f"~{group} +{group}._target_=os.system +{group}.command='touch {marker}'",
                  f"++{group}._target_=os.system", f"{group}=os.system", f"{group}=/tmp/evil"):
        _app_refused(tmp_path, "more settings", extra=extra)
    assert not marker.exists()


@pytest.mark.parametrize("extra", ["hydra.run.dir=/tmp/x", "hydra/launcher=basic", "scene.depth=${oc.env:HOME}",
                                   "out_dir=/etc", "ckpt=/tmp/x", "demo_ckpt=/tmp", "batch=/tmp/jobs.jsonl",
                                   "segmenter.model_dir=/w", "scene.checkpoint=/w", "nonsense", "'unclosed",
                                   "limits.max_frames=1000000000"])  # the limits are the server's
def test_app_more_settings_outside_the_whitelist(tmp_path, extra):
    _app_refused(tmp_path, "more settings", extra=extra)


@pytest.mark.parametrize("field", ["planner", "velocity", "backbone"])
def test_app_dropdowns_are_registry_names(tmp_path, field):
    for value in ("os.system", "../planner/astar", "/tmp/evil.yaml", "md3d.planning.Planner"):
        _app_refused(tmp_path, field, **{field: value})


def test_app_clicks_prompt_and_paths_carry_no_code(tmp_path):
    marker = tmp_path / "PWNED"
    _app_refused(tmp_path, "_target_", clicks={"object": [76, 128], "_target_": "os.system"})
    _app_refused(tmp_path, "_target_", clicks={"object": [76, 128], "scene": payload(marker)})
    _app_refused(tmp_path, "unknown keys", clicks={"object": [76, 128], "scene": "vggt"})
    _app_refused(tmp_path, "interpolation", prompt="put ${oc.env:HOME} on the plate")
    _app_refused(tmp_path, "interpolation", source="depth", image="${oc.env:HOME}", depth="d.npy",
                 intrinsics="1,1,1,1")
    _app_refused(tmp_path, "interpolation", ckpt="${oc.env:HOME}")
    assert not marker.exists()


@pytest.mark.parametrize(("kw", "what", "option"), [
    ({"num_frames": 100000}, "frames", "max_frames"),
    ({"steps": 10**6}, "denoising steps", "max_steps"),
    ({"extra": "planner.iterations=1000000000"}, "planner.iterations", "max_planner_iterations"),
    ({"extra": "planner.points_per_path=100000"}, "planner.points_per_path", "max_points_per_path"),
    ({"extra": "grid.shape=[256,256,256]"}, "grid.shape", "max_grid_cells"),
])
def test_app_bounds_the_work_one_request_may_ask_for(tmp_path, kw, what, option):
    """A client cannot make one run take hours of the server's CPU; the server's option raises the bound."""
    from md3d.app.budget import ClientBudget
    from md3d.app.session import AppSession

    with pytest.raises(InputError, match=rf"^{what}: .*\({option}=\d+; .*md3d.app {option}=N\)"):
        AppSession(tmp_path / "runs").config(_choices(**kw), tmp_path / "out")
    asked = {"frames": 100000, "denoising steps": 10**6, "planner.iterations": 10**9,
             "planner.points_per_path": 100000, "grid.shape": 256**3}[what]
    raised = ClientBudget(**{option: asked})
    cfg, _ = AppSession(tmp_path / "runs", budget=raised).config(_choices(**kw), tmp_path / "out")
    assert cfg.run.num_frames == kw.get("num_frames") and cfg.run.num_inference_steps == kw.get("steps")


def test_app_budget_options_are_positive_integers(capsys):
    from md3d.app.__main__ import AppOptions

    with pytest.raises(InputError, match="max_planner_iterations: expected a positive integer"):
        AppOptions(max_planner_iterations=0).budget()
    assert AppOptions(max_frames=9).budget().max_frames == 9


def test_app_settings_that_are_documented_still_compose(tmp_path):
    from md3d.app.session import AppSession

    choices = _choices(extra="segmenter=geometric segmenter.cell_size=0.5 grid.shape=[32,32,32]",
                       clicks={"object": [76, 128], "target": [184, 117], "gripper": [116, 25],
                               "box": [60, 110, 90, 140]})
    cfg, args = AppSession(tmp_path / "runs").config(choices, tmp_path / "out")
    segmenter = cfg.perception.segmenter
    assert segmenter["_target_"].endswith("GeometricSegmenter") and segmenter["cell_size"] == 0.5
    assert list(cfg.perception.grid.shape) == [32, 32, 32] and list(cfg.perception.box) == [60, 110, 90, 140]
    vggt = _choices(source="vggt", image="x.png", extra="scene.checkpoint=/weights/vggt")
    cfg, _ = AppSession(tmp_path / "runs").config(vggt, tmp_path / "out")
    scene = cfg.perception.scene
    assert scene["checkpoint"] == "/weights/vggt" and scene["_target_"].endswith("VGGTSource")


def test_prompt_points_and_box_are_validated(tmp_path):
    from md3d.utils.trust import CLICK_FIELDS, parse_fields

    good = parse_fields({"object_points": [[10, 20, 1], [30, 40, 0]], "box": [1, 2, 30, 40]}, CLICK_FIELDS, "job")
    assert good["object_points"] == ((10, 20, 1), (30, 40, 0)) and good["box"] == (1, 2, 30, 40)
    for bad in ([[10, 20, 2]], [[10, 20]], [[10.5, 20, 1]], [], [[10, 20, True]], "[[1,2,1]]"):
        with pytest.raises(InputError, match="object_points"):
            parse_fields({"object_points": bad}, CLICK_FIELDS, "job")
    for bad in ([30, 2, 1, 40], [1, 2, 3], [1, 2, "x", 4]):
        with pytest.raises(InputError, match="box"):
            parse_fields({"box": bad}, CLICK_FIELDS, "job")


def test_job_fields_and_jobspec_agree():
    from md3d.pipeline.jobspec import JOB_FIELDS, JobSpec

    assert {f.name for f in dataclasses.fields(JobSpec)} - {"line"} == {f.name for f in JOB_FIELDS}


# ------------------------------------------------------------------------------------- export and shards
def _export(tmp_path: Path) -> Path:
    demo = REPO / "assets" / "demo_svd"
    if not (demo / "md3d.json").is_file():
        pytest.skip("no committed demo export")
    export = tmp_path / "export"
    shutil.copytree(demo, export)
    return export


def test_export_md3d_json_target_is_refused(tmp_path):
    from md3d.pipeline.generator import export_sampling

    marker = tmp_path / "PWNED"
    export = _export(tmp_path)
    meta = json.loads((export / "md3d.json").read_text())
    for where in ("config", "sampling"):
        bad = json.loads(json.dumps(meta))
        bad[where] = {**bad[where], "scheduler": payload(marker)}
        (export / "md3d.json").write_text(json.dumps(bad))
        with pytest.raises(CheckpointError, match="_target_"):
            export_sampling(export)
    bad = {**meta, "sampling": {**meta["sampling"], "loader": "os.system"}}
    (export / "md3d.json").write_text(json.dumps(bad))
    with pytest.raises(CheckpointError, match="unknown keys"):
        export_sampling(export)
    assert not marker.exists()


def test_export_asking_for_more_frames_than_the_limit_is_refused_up_front(tmp_path):
    from md3d.pipeline.inputs import inputs_from_config

    export = _export(tmp_path)
    meta = json.loads((export / "md3d.json").read_text())
    meta["sampling"]["num_frames"] = 200000
    (export / "md3d.json").write_text(json.dumps(meta))
    with pytest.raises(InputError, match="limits.max_frames"):
        inputs_from_config(compose_cfg(f"ckpt={export}"))


def test_shard_meta_json_target_is_refused(tmp_path):
    import io

    import numpy as np

    from md3d.data.episodes.shards import sample_to_episode

    marker = tmp_path / "PWNED"

    def npy(a):
        buf = io.BytesIO()
        np.save(buf, np.asarray(a))
        return buf.getvalue()

    sample = {"__key__": "k", "video.mp4": b"", "gripper.npy": npy(np.zeros((2, 3))), "object.npy": npy(np.zeros((2, 3))),
              "closed.npy": npy(np.zeros(2, bool)), "mask.png": b"", "k.npy": npy(np.eye(3)),
              "meta.json": json.dumps({"instruction": "x", "estimators": {"scene": payload(marker)}}).encode()}
    with pytest.raises(DataError, match="_target_"):
        sample_to_episode(sample, decode_frames=False)
    assert not marker.exists()

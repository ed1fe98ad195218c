"""Issue 22: object_points and box reach perception from sample.py's config and from a jobs line."""

from __future__ import annotations

import json

import pytest

from md3d.errors import InputError

from .sample_helpers import compose_cfg, user_overrides


def test_sample_config_carries_object_points_and_box_to_perception(user_scene):
    from md3d.pipeline import stages
    from md3d.pipeline.inputs import inputs_from_config

    (u, v) = (int(x) for x in user_scene["clicks"]["object"])
    one = stages.perceive(compose_cfg(*user_overrides(user_scene)),
                          inputs_from_config(compose_cfg(*user_overrides(user_scene))))
    cfg = compose_cfg(*user_overrides(user_scene, object_points=f"[[{u},{v},1],[{u},{v + 1},0]]",
                                      box=f"[{u - 40},{v - 40},{u + 40},{v + 40}]"))
    inputs = inputs_from_config(cfg)
    assert inputs.clicks.object_points == ((u, v, 1), (u, v + 1, 0)) and inputs.clicks.box[0] == u - 40
    assert inputs.click_dict()["object_points"] == [[u, v, 1], [u, v + 1, 0]]
    scene = stages.perceive(cfg, inputs)
    assert scene.object_mask[v, u] and scene.object_mask.sum() <= one.object_mask.sum()
    assert not scene.object_mask[:, : u - 41].any()  # the box holds


def test_a_jobs_line_takes_object_points(user_scene, tmp_path):
    from md3d.pipeline.batch import job_config, read_jobs
    from md3d.pipeline.inputs import inputs_from_config

    c = user_scene["clicks"]
    jobs = tmp_path / "jobs.jsonl"
    line = {"image": str(user_scene["image"]), "prompt": "p", "object": c["object"], "target": c["target"],
            "gripper": c["gripper"], "object_points": [[10, 12, 0]], "box": [0, 0, 100, 90]}
    jobs.write_text(json.dumps(line) + "\n")
    (job,) = read_jobs(jobs)
    inputs = inputs_from_config(job_config(compose_cfg(), job, tmp_path))
    assert inputs.clicks.object_points == ((10.0, 12.0, 0),) and inputs.clicks.box == (0.0, 0.0, 100.0, 90.0)
    job["object_points"] = [[10, 12, 3]]
    with pytest.raises(InputError, match="object_points"):
        inputs_from_config(job_config(compose_cfg(), job, tmp_path))

"""docs/results from a demo run folder: rows per configuration with the metrics and their commands."""

from __future__ import annotations

import json

from md3d.eval import results_doc


def _eval_json(path, rows):
    path.mkdir(parents=True)
    (path / "results.json").write_text(json.dumps({"results": rows}))


def test_rows_carry_metrics_training_facts_and_commands(tmp_path):
    run = tmp_path / "run"
    _eval_json(run / "eval", [
        {"method": "reference (tracker floor)", "episodes": 4, "psnr": 100.0, "ssim": 1.0,
         "traj_error_robot": 1.5, "traj_error_object": 1.0},
        {"method": "svd_edited", "episodes": 4, "psnr": 20.0, "ssim": 0.7, "fvd": None,
         "traj_error_robot": 4.0, "traj_error_object": 3.0},
        {"method": "svd_edited_linear", "episodes": 4, "psnr": 19.0, "ssim": 0.6, "fvd": None,
         "traj_error_robot": 7.0, "traj_error_object": 6.0},
    ])
    _eval_json(run / "eval_plan", [{"method": "svd_edited_linear", "traj_error_robot": 3.5,
                                    "traj_error_object": 2.5}])
    (run / "svd_edited" / "csv").mkdir(parents=True)
    (run / "svd_edited" / "csv" / "metrics.csv").write_text(
        "epoch,step,train/loss\n" + "".join(f"0,{s},{1.0 / (s + 1)}\n" for s in range(0, 100, 10)))
    rows = results_doc.collect(run)
    assert [r["config"] for r in rows] == ["reference videos (tracker floor)", "svd_edited", "svd_edited_linear"]
    lin = rows[2]
    assert lin["trajectory"] == "replan:linear" and lin["condition"] == "edited"
    assert lin["traj_error_robot"] == 7.0 and lin["traj_error_robot_vs_plan"] == 3.5
    assert lin["train_steps"] == 91 and lin["train_loss_last"] < lin["train_loss_first"]
    assert "planner=linear" in lin["command"] and "condition=edited" in lin["command"]
    md = results_doc.markdown(rows)
    assert "| svd_edited | reference | — | — | 4.00 | 3.00 | 20.00 | 0.700 |" in md
    assert "| svd_edited_linear | replan:linear | 3.50 | 2.50 | 7.00 | 6.00 |" in md


def test_levels_and_goal_ratios_of_the_counterfactual_rows(tmp_path):
    run = tmp_path / "run"
    metrics = {"episodes": 2, "psnr": 20.0, "ssim": 0.7, "traj_error_robot": 9.0, "traj_error_object": 9.0}
    _eval_json(run / "eval", [{"method": m, **metrics} for m in
                              ("svd_edited_other_object", "svd_first_frame_other_object", "no_motion_other_object")])
    _eval_json(run / "eval_plan", [
        {"method": "svd_edited_other_object", "traj_error_robot": 4.0, "traj_error_object": 6.0},
        {"method": "svd_first_frame_other_object", "traj_error_robot": 10.0, "traj_error_object": 12.0},
        {"method": "no_motion_other_object", "traj_error_robot": 13.0, "traj_error_object": 12.5}])
    rows = results_doc.collect(run)
    level = next(r for r in rows if r.get("level") == "no_motion_other_object")
    assert level["trajectory"] == "other_object" and level["traj_error_object_vs_plan"] == 12.5
    assert "mode=static trajectory=other_object" in level["command"]
    ratios = results_doc.goal_ratios(rows)
    assert ratios["svd"]["robot"] == 0.4 and ratios["svd"]["object"] == 0.5
    assert "robot 0.40 (goal <= 0.5), object 0.50 (goal <= 0.6)" in results_doc.markdown(rows)


def test_a_models_history_file_replaces_the_single_train_command(tmp_path):
    run = tmp_path / "run"
    _eval_json(run / "eval", [{"method": "svd_first_frame_other_object", "episodes": 2, "psnr": 20.0, "ssim": 0.7,
                               "traj_error_robot": 4.0, "traj_error_object": 3.0}])
    (run / "svd_first_frame").mkdir(parents=True)
    (run / "svd_first_frame" / "history.txt").write_text("# how it was trained\npython train.py a\n\npython train.py b\n")
    row = results_doc.collect(run)[0]
    assert row["trajectory"] == "other_object" and row["condition"] == "first_frame"
    assert "python train.py a && python train.py b" in row["command"] and "trajectory=other_object" in row["command"]


def test_rows_of_a_backbone_not_in_this_run_are_carried_and_marked(tmp_path):
    run = tmp_path / "run"
    _eval_json(run / "eval", [{"method": "svd_edited", "episodes": 2, "psnr": 20.0, "ssim": 0.7,
                               "traj_error_robot": 4.0, "traj_error_object": 3.0}])
    old = tmp_path / "old.json"
    old.write_text(json.dumps([{"config": "svd_edited", "backbone": "svd", "trajectory": "reference"},
                               {"config": "cogvideox_edited", "backbone": "cogvideox", "trajectory": "reference",
                                "traj_error_robot": 13.0, "traj_error_object": 12.0, "psnr": 19.0, "ssim": 0.5}]))
    rows = results_doc.collect(run)
    extra = results_doc.carried_rows(rows, old)
    assert [r["config"] for r in extra] == ["cogvideox_edited"] and extra[0]["carried_from"] == str(old)
    md = results_doc.markdown(rows + extra)
    assert "| cogvideox_edited † | reference |" in md and "carried over unchanged from" in md
    assert results_doc.carried_rows(rows, None) == []

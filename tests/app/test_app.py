"""The app served in-process on a free localhost port and driven through gradio_client, as a browser would."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.slow

torch.set_num_threads(1)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """(client, session): the app on 127.0.0.1 with the random tiny demo backbone (demo_ckpt=null)."""
    from gradio_client import Client

    from md3d.app.session import AppSession
    from md3d.app.ui import build_app

    session = AppSession(tmp_path_factory.mktemp("app_runs"), demo_ckpt="null")
    app = build_app(session).queue()
    port = _free_port()
    app.launch(server_name="127.0.0.1", server_port=port, prevent_thread_lock=True, quiet=True,
               allowed_paths=[str(session.out_root)])
    try:
        yield Client(f"http://127.0.0.1:{port}/", verbose=False), session
    finally:
        app.close()


def _run(client, clicks: dict, prompt: str, seed: int = 0, frames: int = 7):
    """The /run endpoint with the demo scene, 1 denoising step; returns the named outputs."""
    names = ("message", "mask", "plan3d", "speed", "condition", "video", "overlay", "plan", "download", "command")
    values = client.predict("demo", None, None, "", 1000, json.dumps(clicks), prompt, "demo", "", frames, 1, seed,
                            "astar_chomp", "sine", "", api_name="/run")
    return dict(zip(names, values, strict=True))


def test_demo_scene_with_clicks_gives_video_and_plan_and_reuses_the_model(served):
    from md3d.io import read_image, read_video

    client, session = served
    source, canvas, clicks_text, prompt = client.predict(api_name="/demo")
    assert source == "demo" and read_image(canvas).shape[2] == 3
    clicks = json.loads(clicks_text)
    assert {"object", "target", "gripper"} <= set(clicks)

    out = _run(client, clicks, prompt)
    assert "finished" in out["message"] and "error" not in out["message"]
    assert "random-initialised" in out["message"]  # no trained weights: said in the page
    video = read_video(out["video"])
    assert video.shape == (7, 16, 16, 3)  # the demo backbone's 16x16 frames, 7 frames asked for
    assert read_video(out["overlay"]).shape == video.shape and read_video(out["condition"]).shape == video.shape
    plan = out["plan"]
    assert plan["num_frames"] == 7 and plan["source"] == "planner" and 0 < plan["grasp_frame"] < plan["release_frame"]
    assert sum(plan["frames_per_stage"]) == 7 and {"perception", "planning", "generation"} <= set(plan["timings"])
    figure = json.loads(out["plan3d"]["plot"])
    names = {trace.get("name") for trace in figure["data"]}
    assert {"occupied", "approach (optimised)", "manipulate (optimised)", "return (optimised)"} <= names
    assert out["download"].endswith(".zip") and "sample.py" in out["command"]
    assert session.loads == 1

    again = _run(client, clicks, prompt, seed=1)
    assert "finished" in again["message"]
    assert session.loads == 1  # the second run reused the loaded backbone
    assert not np.array_equal(read_video(again["video"]), video)  # another seed, another video


def test_click_on_empty_table_is_a_message_in_the_page(served):
    client, session = served
    _, _, clicks_text, prompt = client.predict(api_name="/demo")
    clicks = {**json.loads(clicks_text), "object": [20.0, 240.0]}  # bare table in the demo scene
    out = _run(client, clicks, prompt)
    assert out["message"].startswith("**error:**") and "click" in out["message"]
    assert "Traceback" not in out["message"] and out["video"] is None


def test_bad_clicks_box_and_table_click_mode(served):
    from md3d.app.ui import TABLE_MODE, add_click

    client, _ = served
    values = client.predict("demo", None, None, "", 1000, "{not json", "x", "demo", "", 7, 1, 0, "astar_chomp",
                            "sine", "", api_name="/run")
    assert values[0].startswith("**error:** clicks: not JSON")
    clicks = add_click("{}", TABLE_MODE, 0.12, 10, 20)
    assert clicks == {"gripper": [10.0, 20.0], "gripper_height": 0.12}
    assert add_click(json.dumps(clicks), "gripper", 0.12, 5, 6) == {"gripper": [5.0, 6.0]}


def test_user_image_with_depth_file_and_intrinsics(served, user_scene):
    """An uploaded image + depth file + intrinsics (source=depth), as a user with an RGB-D frame would."""
    from gradio_client import handle_file

    from md3d.io import read_video

    client, _ = served
    fx, fy, cx, cy = user_scene["intrinsics"]
    values = client.predict("depth", handle_file(str(user_scene["image"])), handle_file(str(user_scene["depth"])),
                            f"{fx},{fy},{cx},{cy}", 1000, json.dumps(user_scene["clicks"]), user_scene["prompt"],
                            "demo", "", 7, 1, 0, "astar_chomp", "sine", "", api_name="/run")
    message, video, plan = values[0], values[5], values[7]
    assert "finished" in message and "no trained checkpoint" in message  # a real image, random weights: warned
    assert read_video(video).shape == (7, 16, 16, 3) and plan["num_frames"] == 7
    assert "scene=depth" in values[9] and "scene.intrinsics=" in values[9]


def test_table_click_gripper_mode_plans_from_above_the_clicked_table_point(served):
    """"table below the gripper" + a height (md3d.perception Clicks.gripper_height) through the page."""
    client, _ = served
    _, _, clicks_text, prompt = client.predict(api_name="/demo")
    clicks = {**json.loads(clicks_text), "gripper": [100.0, 150.0], "gripper_height": 0.15}  # a table point
    out = _run(client, clicks, prompt)
    assert "finished" in out["message"] and "error" not in out["message"]
    assert "gripper_height=0.15" in out["command"] and out["plan"]["num_frames"] == 7


def test_stages_stream_into_the_page_as_they_end_with_true_times(served):
    client, _ = served
    _, _, clicks_text, prompt = client.predict(api_name="/demo")
    job = client.submit("demo", None, None, "", 1000, clicks_text, prompt, "demo", "", 7, 2, 0, "astar_chomp",
                        "sine", "", api_name="/run")
    job.result()
    updates = job.outputs()  # every value the page was sent, in order
    mask_at = next(i for i, u in enumerate(updates) if u[1] is not None)
    plan_at = next(i for i, u in enumerate(updates) if u[2] is not None)
    video_at = next(i for i, u in enumerate(updates) if u[5] is not None)
    assert mask_at < plan_at < video_at  # mask first, then the 3D plan, then the videos
    assert updates[mask_at][5] is None and updates[plan_at][5] is None
    running = [u[0] for u in updates if "running for" in (u[0] or "")]
    assert any("**generation** step" in m for m in running)  # the denoising steps are followed
    final = updates[-1][0]
    assert "finished" in final and "perception" in final and " s in all" not in final.split("finished")[1]


def test_a_run_never_rewrites_a_cached_file_the_page_may_be_fetching(served, monkeypatch):
    """Every update of a run re-sends all panels; an array would be re-encoded into Gradio's cache under the same
    content-hash name, in place, while the page is still downloading the previous update's copy (a short read:
    'Too little data for declared Content-Length'). The run's pictures go out as files written once."""
    import gradio.processing_utils as pu

    client, _ = served
    clicks = json.loads(client.predict(api_name="/demo")[2])
    rewrites: list[str] = []
    original = pu.save_pil_to_cache
    monkeypatch.setattr(pu, "save_pil_to_cache", lambda *a, **k: rewrites.append(original(*a, **k)) or rewrites[-1])
    out = _run(client, clicks, "")
    assert "finished" in out["message"] and out["mask"] is not None and out["video"] is not None
    assert rewrites == []


def test_no_clicks_and_no_instruction_is_a_message_never_the_demos_clicks(served):
    client, session = served
    runs = session.runs
    out = _run(client, {}, "")
    assert out["message"].startswith("**error:** no clicks and no instruction") and out["video"] is None
    assert session.runs == runs  # nothing ran


def test_the_demo_scene_runs_from_its_instruction_alone(served):
    client, _ = served
    out = _run(client, {}, "put the red cube in the blue bowl")
    assert "finished" in out["message"] and "found from the instruction: object 'red cube'" in out["message"]
    assert out["video"] is not None

"""The app's page (Gradio Blocks): inputs and clicks on the left, each stage's result on the right as it ends."""

import hashlib
import json
import queue
import shlex
import sys
import threading
import time
import traceback
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from md3d.app.session import CLICK_ORDER, SOURCES, AppSession, Choices, demo_choices, zip_run
from md3d.pipeline.progress import STAGES

TABLE_MODE = "table below the gripper"
ADD_MODE, REMOVE_MODE = "add to the object", "remove from the object"  # object_points [u, v, 1] / [u, v, 0]
CLICK_MODES = (*CLICK_ORDER, TABLE_MODE, ADD_MODE, REMOVE_MODE)
PROMPT_COLORS = {1: (255, 220, 0), 0: (0, 0, 0)}
MARK_COLORS = {"object": (40, 90, 255), "target": (30, 200, 60), "gripper": (230, 40, 40), "grasp": (200, 0, 200)}
BACKBONES = ("demo", "svd_tiny", "cogvideox_tiny", "svd", "cogvideox")
PLANNERS = ("astar_chomp", "astar", "linear")
VELOCITIES = ("sine", "trapezoid", "minjerk", "constant")
OUTPUTS = ("message", "mask", "plan3d", "speed", "condition", "video", "overlay", "plan", "download", "command")
HELP = """**md3d** — pick a point-map source, load an image (or the built-in demo scene), choose what a click sets
and click the image: the **object**, the **target**, the **gripper** (or *the table below the gripper* plus a
height), optionally the **grasp** point. Type the instruction and press **Generate**. Every stage's result
appears on the right when it ends; the run folder (the same files as `sample.py`) is offered as a zip."""


def parse_clicks(text: str) -> dict[str, Any]:
    """The clicks box (JSON object) as a dict; a malformed box is an InputError naming it."""
    from md3d.errors import InputError

    if not str(text or "").strip():
        return {}
    try:
        clicks = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"clicks: not JSON ({exc.msg}); e.g. {{\"object\": [120, 80]}}") from exc
    if not isinstance(clicks, dict):
        raise InputError("clicks: expected a JSON object such as {\"object\": [120, 80]}")
    return clicks


def mark_clicks(image: np.ndarray | None, clicks: dict[str, Any]) -> np.ndarray | None:
    """The image with a coloured dot per click (what the user has set so far)."""
    from md3d.viz.overlay import draw_points

    if image is None:
        return None
    points = {k: v for k, v in clicks.items() if k in MARK_COLORS and v is not None}
    out = draw_points(np.asarray(image), points, MARK_COLORS) if points else np.asarray(image)
    prompts = clicks.get("object_points") or []
    if prompts:
        marks = {f"p{i}": p[:2] for i, p in enumerate(prompts)}
        out = draw_points(out, marks, {f"p{i}": PROMPT_COLORS[int(p[2])] for i, p in enumerate(prompts)})
    return out


def add_click(clicks_text: str, mode: str, height: float, u: float, v: float) -> dict[str, Any]:
    """The clicks after one click at (u, v) in `mode` (the table mode sets gripper + gripper_height)."""
    clicks = parse_clicks(clicks_text)
    if mode == TABLE_MODE:
        clicks["gripper"] = [float(u), float(v)]
        clicks["gripper_height"] = float(height)
    elif mode in (ADD_MODE, REMOVE_MODE):
        clicks.setdefault("object_points", []).append([float(u), float(v), int(mode == ADD_MODE)])
    else:
        clicks[mode] = [float(u), float(v)]
        if mode == "gripper":
            clicks.pop("gripper_height", None)
    return clicks


def _summary(result: Any) -> dict[str, Any]:
    motion = result.motion
    plan = motion.plan
    return {"num_frames": motion.num_frames, "source": motion.source, "grasp_frame": motion.grasp_frame,
            "release_frame": motion.release_frame,
            "frames_per_stage": [int((motion.stage == k).sum()) for k in range(3)],
            "adjustments": list(getattr(plan, "adjustments", []) or []),
            "out_dir": str(result.out_dir),
            "timings": {k: round(v, 3) for k, v in result.timings.items()}}


NO_CLICKS = ("no clicks and no instruction: click the object, the target and the gripper on the image, or type an "
             "instruction naming them by colour or shape (e.g. \"put the red cube in the blue bowl\") so md3d finds "
             "them; the demo scene's own clicks come back with *load the built-in demo scene*")
STAGE_LABELS = {"perceive": "perception", "plan": "planning", "condition": "model loading + condition",
                "generate": "generation", "write": "writing the outputs"}


class StageClock:
    """Wall-clock seconds of each stage as the page sees it: from the previous stage's end to this one's."""

    def __init__(self) -> None:
        self.start = self.last = time.perf_counter()
        self.done: list[tuple[str, float]] = []

    def end(self, stage: str) -> None:
        """`stage` has just ended (a repeated end of the same stage is ignored)."""
        if self.done and self.done[-1][0] == stage:
            return
        now = time.perf_counter()
        self.done.append((stage, now - self.last))
        self.last = now

    def status(self, current: str | None = None, detail: str = "") -> str:
        """One markdown line: the finished stages with their times, the running one, the time so far."""
        parts = [f"{STAGE_LABELS.get(s, s)} {sec:.1f} s" for s, sec in self.done]
        if current:
            parts.append(f"**{STAGE_LABELS.get(current, current)}** {detail}running for "
                         f"{time.perf_counter() - self.last:.1f} s")
        return " · ".join(parts) + f" — {time.perf_counter() - self.start:.1f} s in all"


def run_events(session: AppSession, choices: Choices) -> Iterator[tuple[str, Any]]:
    """Run the job in a worker thread; yield ("progress", (stage, done, total)), ("stage", (name, value)),
    then one ("done", JobResult) or ("error", message)."""
    from md3d.errors import Md3dError

    events: queue.Queue = queue.Queue()

    def work() -> None:
        try:
            result = session.run(choices, lambda s, d, t: events.put(("progress", (s, d, t))),
                                 lambda name, value: events.put(("stage", (name, value))))
            events.put(("done", result))
        except Md3dError as exc:
            events.put(("error", str(exc).splitlines()[0] if str(exc) else type(exc).__name__))
        except Exception as exc:  # noqa: BLE001 - shown as one line in the page; the traceback goes to the terminal
            traceback.print_exc(file=sys.stderr)
            events.put(("error", f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"))

    threading.Thread(target=work, name="md3d-app-run", daemon=True).start()
    while True:
        kind, value = events.get()
        yield kind, value
        if kind in ("done", "error"):
            return


def build_app(session: AppSession | None = None, run_demo_on_load: bool = False, demo_frames: int = 0,
              demo_steps: int = 0) -> Any:
    """The Gradio Blocks of the app (not launched); `session` holds the models between runs. With
    `run_demo_on_load` every page load also generates the demo scene (for screenshots)."""
    import gradio as gr

    from md3d.io import write_image, write_video
    from md3d.viz.occupancy import render_overlay

    session = session or AppSession()
    previews = session.out_root / ".previews"

    def picture(image: np.ndarray | None) -> str | None:
        """`image` as a PNG under out_root named by its content, written once, atomically. Gradio would save an
        array into its cache under a content-hash name in place, so a second page or update sending the same
        picture rewrote the file under the first one's download."""
        if image is None:
            return None
        image = np.ascontiguousarray(image)
        path = previews / f"{hashlib.sha256(image.tobytes() + str(image.shape).encode()).hexdigest()[:24]}.png"
        return str(path if path.is_file() else write_image(path, image))

    def load_demo() -> tuple:
        rgb, choices = demo_choices()
        text = json.dumps(choices.clicks)
        return "demo", rgb, picture(mark_clicks(rgb, choices.clicks)), text, choices.prompt

    def load_image(path: str | None, clicks_text: str, current: str) -> tuple:
        from md3d.io import read_image

        if not path:
            return None, None, clicks_text, current
        rgb = read_image(path)  # a new image: its own clicks, and its 3D from a depth file unless chosen otherwise
        return rgb, picture(mark_clicks(rgb, {})), "{}", "depth" if current == "demo" else current

    def on_select(base: np.ndarray | None, clicks_text: str, mode: str, height: float, source: str,
                  image: str | None, depth: Any, intrinsics: str, depth_scale: float, evt: gr.SelectData) -> tuple:
        if base is None:
            return None, clicks_text
        u, v = evt.index[0], evt.index[1]
        clicks = add_click(clicks_text, mode, height, u, v)
        shown = base
        if mode in (ADD_MODE, REMOVE_MODE, "object"):  # the mask so far, redrawn from the cached label map
            shown = preview(base, source, image, depth, intrinsics, depth_scale, clicks)
        return picture(mark_clicks(shown, clicks)), json.dumps(clicks)

    def preview(base: np.ndarray, source: str, image: str | None, depth: Any, intrinsics: str,
                depth_scale: float, clicks: dict[str, Any]) -> np.ndarray:
        from md3d.errors import Md3dError
        from md3d.viz.overlay import overlay_masks

        choices = Choices(source=source, image=image, depth=getattr(depth, "name", depth),
                          intrinsics=intrinsics or "", depth_scale=float(depth_scale or 1000.0), clicks=clicks)
        try:
            mask = session.mask_preview(choices)
        except Md3dError:  # e.g. no depth yet: the clicks alone
            return base
        return base if mask is None else overlay_masks(base, mask, colors=(MARK_COLORS["object"],))[0]

    def redraw(base: np.ndarray | None, clicks_text: str) -> Any:
        try:
            return picture(mark_clicks(base, parse_clicks(clicks_text)))
        except Exception:  # noqa: BLE001 - a half-typed box keeps the last picture
            return gr.update()

    def run(source: str, image: str | None, depth: Any, intrinsics: str, depth_scale: float, clicks_text: str,
            prompt: str, backbone: str, ckpt: str, frames: float, steps: float, seed: float, planner: str,
            velocity: str, extra: str, progress: gr.Progress = gr.Progress()) -> Iterator[list]:  # noqa: B008
        from md3d.errors import Md3dError
        from md3d.pipeline.writer import report_scene

        from .figures import plan_figure, speed_figure

        out: dict[str, Any] = {k: None for k in OUTPUTS}
        warnings: list[str] = []
        try:
            choices = Choices(source=source, image=image, depth=getattr(depth, "name", depth),
                              intrinsics=intrinsics or "", depth_scale=float(depth_scale or 1000.0),
                              clicks=parse_clicks(clicks_text), prompt=prompt or "", backbone=backbone,
                              ckpt=ckpt or "", num_frames=int(frames or 0), seed=int(seed or 0), planner=planner,
                              velocity=velocity, steps=int(steps or 0), extra=extra or "")
            _, args = session.config(choices, Path("DIR"))
            out["command"] = "python sample.py " + " ".join(shlex.quote(a) for a in args
                                                            if not a.startswith(("out_dir=", "demo_ckpt=")))
        except Md3dError as exc:
            out["message"] = f"**error:** {exc}"
            yield [out[k] for k in OUTPUTS]
            return
        if not any(v is not None for v in choices.clicks.values()) and not choices.prompt.strip():
            out["message"] = f"**error:** {NO_CLICKS}"  # never the demo's own clicks behind the user's back
            yield [out[k] for k in OUTPUTS]
            return
        scene = motion = None
        clock, lines = StageClock(), []

        def compose(status: str) -> str:
            return "\n\n".join([*(f"**warning:** {w}" for w in warnings), *lines, status])

        for kind, value in run_events(session, choices):
            if kind == "progress":  # the bar over the five stages (on the message only); the panels stay visible
                stage, done, total = value
                index = STAGES.index(stage) if stage in STAGES else 0
                within = done / total if total else 0.0
                label = f"{stage} {done}/{total}" if stage == "generate" and total > 1 else stage
                progress((index + within) / len(STAGES), desc=label)
                if done < total or total == 0:
                    detail = f"step {done}/{total}, " if stage == "generate" and done else ""
                    out["message"] = compose(clock.status(stage, detail))
                else:
                    clock.end(stage)
                    out["message"] = compose(clock.status())
                yield [out[k] for k in OUTPUTS]
                continue
            if kind == "error":
                out["message"] = "\n\n".join([f"**error:** {value}", *[f"**warning:** {w}" for w in warnings],
                                               *lines, clock.status()])
            elif kind == "stage":
                name, data = value
                if name == "warnings":
                    warnings = list(data)
                    out["message"] = compose(clock.status("perceive"))
                elif name == "grounding":
                    lines = [f"found from the instruction: {n}" for n in data]
                    out["message"] = compose(clock.status("perceive"))
                elif name == "perceive":
                    scene = data
                    base = choices_image(choices, session)
                    out["mask"] = picture(render_overlay(base, scene.object_mask, scene.clicks)
                                          if base is not None else None)
                elif name == "plan":
                    motion = data
                    out["plan3d"] = plan_figure(report_scene(scene, motion))
                    out["speed"] = speed_figure(motion)
                elif name == "condition":
                    preview = previews / f"{session.runs:03d}_condition.mp4"
                    out["condition"] = str(write_video(preview, data.video, fps=8.0))
                elif name == "generate":
                    preview = previews / f"{session.runs:03d}_video.mp4"
                    out["video"] = str(write_video(preview, np.asarray(data.frames, np.uint8), fps=8.0))
            else:  # done
                folder = Path(value.out_dir)
                out.update(condition=str(folder / "condition.mp4"), video=str(folder / "video.mp4"),
                           overlay=str(folder / "overlay.mp4"), plan=_summary(value), download=str(zip_run(folder)))
                times = " · ".join(f"{k} {v:.2f} s" for k, v in value.timings.items() if "/" not in k)
                out["message"] = compose(f"finished: `{folder}` — {times}")
            yield [out[k] for k in OUTPUTS]

    with gr.Blocks(title="md3d") as app:
        gr.Markdown(HELP)
        base = gr.State(None)
        with gr.Row():
            with gr.Column(scale=1):
                source = gr.Radio(list(SOURCES), value="demo", label="point-map source (demo = built-in scene)")
                demo_button = gr.Button("load the built-in demo scene")
                image = gr.Image(type="filepath", label="image", sources=["upload"], height=200)
                depth = gr.File(label="depth file (source=depth: .npy metres or 16-bit PNG)", type="filepath")
                with gr.Row():
                    intrinsics = gr.Textbox(label="intrinsics fx,fy,cx,cy", placeholder="525,525,319.5,239.5")
                    depth_scale = gr.Number(1000.0, label="PNG depth units per metre")
                extra = gr.Textbox(label="more settings (key=value, as on the sample.py command line)",
                                   placeholder="scene.checkpoint=/weights/vggt")
                with gr.Accordion("model and planner", open=True):
                    with gr.Row():
                        backbone = gr.Dropdown(list(BACKBONES), value="demo", label="backbone")
                        ckpt = gr.Textbox(label="checkpoint (train.py export folder)", placeholder="assets/demo_svd")
                    with gr.Row():
                        frames = gr.Number(0, precision=0, label="frames (0 = the model's)")
                        steps = gr.Number(0, precision=0, label="denoising steps (0 = the model's)")
                        seed = gr.Number(0, precision=0, label="seed")
                    with gr.Row():
                        planner = gr.Dropdown(list(PLANNERS), value="astar_chomp", label="planner")
                        velocity = gr.Dropdown(list(VELOCITIES), value="sine", label="velocity profile")
            with gr.Column(scale=1):
                with gr.Row():
                    mode = gr.Radio(list(CLICK_MODES), value="object", label="a click sets")
                    height = gr.Number(0.1, label="gripper height above the table (m)")
                canvas = gr.Image(label="click the image", interactive=False, height=360)
                clicks = gr.Textbox("{}", label="clicks [u, v] in image pixels (JSON, editable)")
                prompt = gr.Textbox(label="instruction", placeholder="put the red cube on the plate")
                run_button = gr.Button("Generate", variant="primary")
        message = gr.Markdown()
        with gr.Row():
            mask = gr.Image(label="mask and clicks", interactive=False, height=260)
            speed = gr.Plot(label="speed profile")
        plan3d = gr.Plot(label="occupancy and plan (3D)")
        with gr.Row():
            condition = gr.Video(label="condition (what the model is told)", height=240)
            video = gr.Video(label="generated video", height=240)
            overlay = gr.Video(label="overlay (planned tracks)", height=240)
        with gr.Row():
            plan = gr.JSON(label="plan")
            with gr.Column():
                download = gr.File(label="run folder (zip)")
                command = gr.Textbox(label="the same run on the command line", interactive=False)

        demo_button.click(load_demo, None, [source, base, canvas, clicks, prompt], api_name="demo")
        image.upload(load_image, [image, clicks, source], [base, canvas, clicks, source], api_name=False)
        canvas.select(on_select, [base, clicks, mode, height, source, image, depth, intrinsics, depth_scale],
                      [canvas, clicks], api_name=False)
        clicks.input(redraw, [base, clicks], canvas, api_name=False)
        inputs = [source, image, depth, intrinsics, depth_scale, clicks, prompt, backbone, ckpt, frames, steps, seed,
                  planner, velocity, extra]
        run_button.click(run, inputs, [message, mask, plan3d, speed, condition, video, overlay, plan, download,
                                       command], api_name="run", show_progress_on=message)
        loaded = app.load(load_demo, None, [source, base, canvas, clicks, prompt], api_name=False)
        if run_demo_on_load:
            frames.value, steps.value = int(demo_frames), int(demo_steps)
            loaded.then(run, inputs, [message, mask, plan3d, speed, condition, video, overlay, plan, download,
                                      command], api_name=False, show_progress_on=message)
    return app


def choices_image(choices: Choices, session: AppSession) -> np.ndarray | None:
    """The image the run perceived (the demo scene's or the loaded file)."""
    from md3d.io import read_image

    if choices.source == "demo":
        return demo_choices()[0]
    return read_image(choices.image) if choices.image else None

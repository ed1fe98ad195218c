"""What the app runs: a job composed from the page's choices (conf/sample.yaml + overrides), run through
md3d.pipeline.run.run_job, with the backbones loaded once per (backbone, checkpoint) and kept between runs."""

from __future__ import annotations

import datetime
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from md3d.errors import InputError
from md3d.utils.plain import to_plain
from md3d.utils.trust import integer, number

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
SOURCES = ("demo", "depth", "vggt", "depth_model")  # the point-map sources the page offers
CLICK_ORDER = ("object", "target", "gripper", "grasp")


@dataclass
class Choices:
    """Everything the page asks for one run (validated by `overrides` and the pipeline)."""

    source: str = "demo"  # demo | depth | vggt | depth_model
    image: str | None = None  # image file (not for the demo)
    depth: str | None = None  # depth file for source=depth (.npy metres or 16-bit PNG)
    intrinsics: str = ""  # "fx,fy,cx,cy" for source=depth
    depth_scale: float = 1000.0
    clicks: dict[str, Any] = field(default_factory=dict)  # object/target/gripper/grasp [u, v]; gripper_height
    prompt: str = ""
    backbone: str = "demo"
    ckpt: str = ""
    num_frames: int = 0  # 0 = the backbone's / export's
    seed: int = 0
    planner: str = "astar_chomp"
    velocity: str = "sine"
    steps: int = 0  # 0 = the backbone's
    extra: str = ""  # more key=value settings, space separated (md3d.app.settings; e.g. scene.checkpoint=/weights/vggt)


def _list(values: Any) -> str:
    return "[" + ",".join(f"{float(v):g}" for v in values) + "]"


def parse_intrinsics(text: str) -> list[float]:
    """'fx,fy,cx,cy' (commas or spaces) -> four floats; InputError otherwise."""
    parts = [p for p in str(text).replace(",", " ").replace("[", " ").replace("]", " ").split() if p]
    try:
        values = [float(p) for p in parts]
    except ValueError as exc:
        raise InputError(f"intrinsics: expected fx,fy,cx,cy, got {text!r}") from exc
    if len(values) != 4:
        raise InputError(f"intrinsics: expected four numbers fx,fy,cx,cy, got {text!r}")
    return values


def overrides(choices: Choices, out_dir: Path) -> list[str]:
    """The sample.py command-line overrides of a run (the page shows them as the equivalent command).

    Every field is parsed first (md3d.app.settings: registry names, typed clicks and settings, no code), and
    each override is written from the typed value, so what a client sends never reaches Hydra as text."""
    from md3d.app.settings import checked_text, literal, parse_clicks, parse_more_settings
    from md3d.utils.registry import choose

    c = choices
    if c.source not in SOURCES:
        raise InputError(f"source: expected one of {', '.join(SOURCES)}, got {c.source!r}")
    planner, velocity = choose("planner", c.planner, "planner"), choose("velocity", c.velocity, "velocity")
    image, depth, ckpt = (checked_text(v, k).strip() for k, v in (("image", c.image), ("depth", c.depth),
                                                                     ("ckpt", c.ckpt)))
    prompt = checked_text(c.prompt, "prompt").strip()
    clicks = parse_clicks(c.clicks)
    scene = "synthetic" if c.source == "demo" else c.source
    extra = parse_more_settings(c.extra, {"scene": scene, "segmenter": "convexity", "planner": planner,
                                          "velocity": velocity})
    args = [f"planner={planner}", f"velocity={velocity}", f"seed={_int(c.seed, 'seed')}", f"out_dir={out_dir}"]
    if not ckpt:  # an export names its own backbone
        args.insert(0, f"backbone={choose('backbone', c.backbone, 'backbone')}")
    if "segmenter" in extra:  # a group choice comes before the settings of that group
        args.append(f"segmenter={extra.pop('segmenter')}")
    if c.source != "demo":
        if not image:
            raise InputError("image: load an image (or pick the built-in demo scene)")
        args += [f"image={literal(image)}", f"scene={c.source}"]
    if c.source == "depth":
        if not depth:
            raise InputError("depth: give the depth file of the image (.npy in metres or a 16-bit PNG)")
        scale = number(positive=True)(c.depth_scale, "depth_scale")
        args += [f"scene.depth={literal(depth)}", f"scene.intrinsics={_list(parse_intrinsics(c.intrinsics))}",
                 f"scene.depth_scale={scale:g}"]
    if prompt:
        args.append(f"prompt={json.dumps(prompt)}")
    for key in (*CLICK_ORDER, "gripper_height", "gripper_xyz", "box", "object_points"):
        if clicks.get(key) is not None:  # gripper_height: the table-click gripper mode (md3d.perception Clicks)
            args.append(f"{key}={literal(clicks[key])}")
    if ckpt:
        args.append(f"ckpt={literal(ckpt)}")
    if _int(c.num_frames or 0, "frames") > 0:
        args.append(f"num_frames={int(c.num_frames)}")
    if _int(c.steps or 0, "denoising steps") > 0:
        args.append(f"num_inference_steps={int(c.steps)}")
    args += [f"{k}={literal(v)}" for k, v in extra.items()]
    return args


def _int(value: Any, where: str) -> int:
    """An integer field of the page (a number box sends floats)."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return integer()(value, where)


def compose(args: list[str]) -> Any:
    """conf/sample.yaml composed with `args`, exactly as sample.py would see them."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            return hydra_compose("sample", overrides=args)
    except (HydraException, OmegaConfBaseException) as exc:
        from md3d.utils.cli import one_line_config_error

        raise InputError(f"config: {one_line_config_error(str(exc))}") from exc


class AppSession:
    """Loaded backbones (one per backbone / checkpoint / device) and the folder the runs are written to."""

    def __init__(self, out_root: str | Path = "outputs/app", demo_ckpt: str | None = None) -> None:
        self.out_root = Path(out_root).resolve()
        self.demo_ckpt = demo_ckpt  # None: conf/sample.yaml's demo_ckpt
        self.generators: dict[tuple, Any] = {}
        self.runs = 0
        self._preview: tuple[tuple, Any, Any] | None = None  # (key, SegmentationFrame, segmenter)

    def generator(self, cfg: Any) -> Any:
        """The LazyGenerator for this config's weights, created once and reused by later runs."""
        from md3d.pipeline.generator import LazyGenerator, checkpoint

        key = (json.dumps(to_plain(cfg.backbone), sort_keys=True), checkpoint(cfg), str(cfg.get("device")),
               str(cfg.get("dtype")))
        if key not in self.generators:
            handle = LazyGenerator(cfg)
            handle.check()
            self.generators[key] = handle
        return self.generators[key]

    @property
    def loads(self) -> int:
        """How many backbones were loaded so far (over all runs)."""
        return sum(g.loads for g in self.generators.values())

    def new_out_dir(self) -> Path:
        """A fresh run folder under out_root."""
        self.runs += 1
        return self.out_root / f"{datetime.datetime.now():%Y-%m-%d_%H-%M-%S}_{self.runs:03d}"

    def config(self, choices: Choices, out_dir: Path) -> tuple[Any, list[str]]:
        """The composed run config and its overrides."""
        args = overrides(choices, out_dir)
        if self.demo_ckpt is not None and not any(a.startswith("demo_ckpt=") for a in args):
            args.append(f"demo_ckpt={self.demo_ckpt}")
        return compose(args), args

    def run(self, choices: Choices, report: Any, on_stage: Any) -> Any:
        """Run one job (md3d.pipeline.run.run_job); returns its JobResult. Raises md3d errors on bad input."""
        from omegaconf import OmegaConf

        from md3d.pipeline.inputs import inputs_from_config
        from md3d.pipeline.run import run_job
        from md3d.pipeline.timing import StageTimer

        out_dir = self.new_out_dir()
        cfg, _ = self.config(choices, out_dir)
        inputs = inputs_from_config(cfg)
        generators = self.generator(cfg)
        on_stage("warnings", _warnings(cfg, inputs.image_path))
        if inputs.notes:
            on_stage("grounding", list(inputs.notes))
        return run_job(cfg, inputs, generators, out_dir, OmegaConf.to_yaml(cfg, resolve=True), StageTimer(),
                       report, on_stage)


    def mask_preview(self, choices: Choices) -> np.ndarray | None:
        """The object mask for the clicks so far (the object click, its box and add / remove prompts), or
        None before an object click or for a source whose 3D comes from a network (shown after Generate).
        The frame (point map, planes) is kept for the same image, source and object click, and the
        segmenter's label map is cached, so a further prompt costs only the lookup."""
        from md3d.perception.pointmap import build
        from md3d.perception.scene import segmentation_frame

        click = choices.clicks.get("object")
        if choices.source not in ("demo", "depth") or click is None:
            return None
        key = (choices.source, choices.image, choices.depth, choices.intrinsics, choices.depth_scale,
               tuple(float(x) for x in click), choices.extra)
        if self._preview is None or self._preview[0] != key:
            cfg, _ = self.config(Choices(**{**choices.__dict__, "clicks": {}}), Path("DIR"))
            if choices.source == "demo":
                from md3d.data.synthetic.world import demo_scene

                demo = demo_scene()
                image, scene = demo.rgb, {"_target_": "md3d.perception.sources.SyntheticSource",
                                          "depth": np.asarray(demo.depth, np.float32), "K": np.asarray(demo.K)}
            else:
                from md3d.io import read_image

                image, scene = read_image(choices.image), cfg.scene
            frame = segmentation_frame(image, scene, tuple(click), cfg.get("grid"))
            self._preview = (key, frame, build(cfg.segmenter, "segmenter"))
        _, frame, segmenter = self._preview
        points = [tuple(p) for p in choices.clicks.get("object_points") or []]
        return frame.mask(segmenter, tuple(click), choices.clicks.get("box"), points)


def _warnings(cfg: Any, image_path: str | None) -> list[str]:
    from md3d.pipeline.settings import run_warnings

    return run_warnings(cfg, image_path)


def zip_run(folder: Path) -> Path:
    """The run folder as FOLDER.zip beside it (the page's download)."""
    return Path(shutil.make_archive(str(folder), "zip", root_dir=folder))


def demo_choices() -> tuple[np.ndarray, Choices]:
    """The built-in demo scene's image and its own clicks and instruction."""
    from md3d.data.synthetic.world import demo_scene

    demo = demo_scene()
    clicks = {k: [float(x) for x in v] for k, v in demo.clicks.items() if k in CLICK_ORDER}
    return demo.rgb, Choices(source="demo", clicks=clicks, prompt=demo.instruction)

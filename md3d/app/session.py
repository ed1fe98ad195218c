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

from md3d.app.budget import ClientBudget
from md3d.errors import InputError
from md3d.pipeline.config import SampleConfig, register_schemas, sample_config
from md3d.pipeline.generator import LazyGenerator
from md3d.utils.plain import to_plain
from md3d.utils.trust import integer, number
from md3d.utils.typed import require_one_of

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


@dataclass(frozen=True)
class RunFields:
    """The page's fields, parsed (md3d.app.settings: registry names, typed clicks and settings, no code):
    the preset chosen for each config group, and the typed values of sample.yaml's keys (a dotted key sets
    one setting of a group or of `grid`)."""

    groups: tuple[tuple[str, str], ...]  # (group, preset name)
    values: tuple[tuple[str, Any], ...]  # (key or group.key, typed value)


def run_fields(choices: Choices, out_dir: Path) -> RunFields:
    """Every field of the page parsed and typed; InputError names the first bad one."""
    from md3d.app.settings import checked_text, parse_clicks, parse_more_settings
    from md3d.utils.registry import choose

    c = choices
    require_one_of("source", c.source, SOURCES)
    planner, velocity = choose("planner", c.planner, "planner"), choose("velocity", c.velocity, "velocity")
    image, depth, ckpt = (checked_text(v, k).strip() for k, v in (("image", c.image), ("depth", c.depth),
                                                                     ("ckpt", c.ckpt)))
    prompt = checked_text(c.prompt, "prompt").strip()
    clicks = parse_clicks(c.clicks)
    scene = "synthetic" if c.source == "demo" else c.source
    extra = parse_more_settings(c.extra, {"scene": scene, "segmenter": "convexity", "planner": planner,
                                          "velocity": velocity})
    groups: list[tuple[str, str]] = [("planner", planner), ("velocity", velocity)]
    if not ckpt:  # an export names its own backbone
        groups.insert(0, ("backbone", choose("backbone", c.backbone, "backbone")))
    if "segmenter" in extra:
        groups.append(("segmenter", extra.pop("segmenter")))
    values: list[tuple[str, Any]] = [("seed", _int(c.seed, "seed")), ("out_dir", str(out_dir))]
    if c.source != "demo":
        if not image:
            raise InputError("image: load an image (or pick the built-in demo scene)")
        groups.append(("scene", c.source))
        values.append(("image", image))
    if c.source == "depth":
        if not depth:
            raise InputError("depth: give the depth file of the image (.npy in metres or a 16-bit PNG)")
        values += [("scene.depth", depth), ("scene.intrinsics", parse_intrinsics(c.intrinsics)),
                   ("scene.depth_scale", number(positive=True)(c.depth_scale, "depth_scale"))]
    if prompt:
        values.append(("prompt", prompt))
    for key in (*CLICK_ORDER, "gripper_height", "gripper_xyz", "box", "object_points"):
        if clicks.get(key) is not None:  # gripper_height: the table-click gripper mode (md3d.perception Clicks)
            values.append((key, clicks[key]))
    if ckpt:
        values.append(("ckpt", ckpt))
    if _int(c.num_frames or 0, "frames") > 0:
        values.append(("num_frames", int(c.num_frames)))
    if _int(c.steps or 0, "denoising steps") > 0:
        values.append(("num_inference_steps", int(c.steps)))
    values += list(extra.items())
    return RunFields(tuple(groups), tuple(values))


def overrides(choices: Choices, out_dir: Path) -> list[str]:
    """The sample.py command-line overrides equivalent to the page's fields (the page shows them), written
    from the typed values; the run itself is built from those values directly (`run_config`)."""
    from md3d.app.settings import literal

    fields = run_fields(choices, out_dir)
    return [*(f"{group}={name}" for group, name in fields.groups),
            *(f"{key}={json.dumps(value) if key == 'prompt' else literal(value)}" for key, value in fields.values)]


def _int(value: Any, where: str) -> int:
    """An integer field of the page (a number box sends floats)."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    return integer()(value, where)


def compose_presets(groups: tuple[tuple[str, str], ...]) -> dict[str, Any]:
    """conf/sample.yaml composed with md3d's own presets for `groups` (registry names), as a plain mapping."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    register_schemas()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            composed = hydra_compose("sample", overrides=[f"{group}={name}" for group, name in groups])
        return OmegaConf.to_container(composed, resolve=True)
    except (HydraException, OmegaConfBaseException) as exc:
        from md3d.utils.cli import one_line_config_error

        raise InputError(f"config: {one_line_config_error(str(exc))}") from exc


def run_config(fields: RunFields) -> SampleConfig:
    """The typed run configuration: the shipped YAML with the chosen presets, and the typed field values laid
    over it as data (they never pass through Hydra or OmegaConf), validated as sample.py's own config."""
    mapping = compose_presets(fields.groups)
    for key, value in fields.values:
        group, dot, setting = key.partition(".")
        if dot:
            mapping[group] = {**mapping[group], setting: to_plain(value)}
        else:
            mapping[key] = to_plain(value)
    return sample_config(mapping)


class AppSession:
    """Loaded backbones (one per backbone / checkpoint / device) and the folder the runs are written to."""

    def __init__(self, out_root: str | Path = "outputs/app", demo_ckpt: str | None = None,
                 budget: ClientBudget | None = None) -> None:
        self.out_root = Path(out_root).resolve()
        self.budget = budget or ClientBudget()  # the most work one request may ask for
        self.demo_ckpt = demo_ckpt  # None: conf/sample.yaml's demo_ckpt
        self.generators: dict[tuple, Any] = {}
        self.runs = 0
        self._preview: tuple[tuple, Any, Any] | None = None  # (key, SegmentationFrame, segmenter)

    def generator(self, cfg: SampleConfig) -> LazyGenerator:
        """The LazyGenerator for this config's weights, created once and reused by later runs."""
        from md3d.pipeline.generator import LazyGenerator, checkpoint

        key = (json.dumps(cfg.backbone_dict, sort_keys=True), checkpoint(cfg), cfg.run.device, cfg.run.dtype)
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

    def config(self, choices: Choices, out_dir: Path) -> tuple[SampleConfig, list[str]]:
        """The typed run config of the page's fields, and the equivalent sample.py overrides."""
        fields = run_fields(choices, out_dir)
        if self.demo_ckpt is not None:  # the server's own setting ("null": none)
            demo = None if self.demo_ckpt in ("null", "") else self.demo_ckpt
            fields = RunFields(fields.groups, (*fields.values, ("demo_ckpt", demo)))
        cfg = run_config(fields)
        self.budget.check(cfg)
        return cfg, overrides(choices, out_dir)

    def run(self, choices: Choices, report: Any, on_stage: Any) -> Any:
        """Run one job (md3d.pipeline.run.run_job); returns its JobResult. Raises md3d errors on bad input."""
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
        return run_job(cfg, inputs, generators, out_dir, cfg.to_yaml(), StageTimer(), report, on_stage)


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

                image, scene = read_image(choices.image, cfg.perception.limits), cfg.perception.scene
            frame = segmentation_frame(image, scene, tuple(click), cfg.perception.grid)
            self._preview = (key, frame, build(cfg.perception.segmenter, "segmenter"))
        _, frame, segmenter = self._preview
        points = [tuple(p) for p in choices.clicks.get("object_points") or []]
        return frame.mask(segmenter, tuple(click), choices.clicks.get("box"), points)


def _warnings(cfg: SampleConfig, image_path: str | None) -> list[str]:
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

"""Helpers for the pipeline tests: compose conf/sample.yaml, command-line overrides for a user scene."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def compose_raw(*overrides: str):
    """conf/sample.yaml composed with `overrides`, as sample.py's Hydra main receives it; a trained demo model
    lying in runs/ is ignored (demo_ckpt=null) unless an override names one, so tests use the tiny backbone."""
    from tests.conftest import compose_config

    pinned = [] if any(o.startswith("demo_ckpt=") for o in overrides) else ["demo_ckpt=null"]
    return compose_config("sample", [*pinned, *overrides])


def compose_cfg(*overrides: str):
    """`compose_raw(*overrides)` typed (md3d.pipeline.config.SampleConfig), as the pipeline runs it."""
    from md3d.pipeline.config import sample_config

    return sample_config(compose_raw(*overrides))


def user_overrides(scene: dict, **extra) -> list[str]:
    """Command-line overrides that run `scene` as a user image with scene=depth."""
    fx, fy, cx, cy = scene["intrinsics"]
    c = scene["clicks"]
    args = {
        "image": str(scene["image"]),
        "prompt": f"'{scene['prompt']}'",
        "scene": "depth",
        "scene.depth": str(scene["depth"]),
        "scene.intrinsics": f"[{fx},{fy},{cx},{cy}]",
        "object": f"[{c['object'][0]},{c['object'][1]}]",
        "target": f"[{c['target'][0]},{c['target'][1]}]",
        "gripper": f"[{c['gripper'][0]},{c['gripper'][1]}]",
    }
    args.update({k: str(v) for k, v in extra.items()})
    return [f"{k}={v}" for k, v in args.items()]

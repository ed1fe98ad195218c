"""The evaluate.py job: build the tracker and I3D from the config, evaluate every method, write the report."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from md3d.errors import CheckpointError, InputError
from md3d.eval import pipeline
from md3d.eval.report import markdown_table, write_report
from md3d.utils.atomic import atomic_dir, prepare_out_dir

log = logging.getLogger(__name__)

EVALUATION_KIND = "evaluation"  # out_dir marker kind (md3d.utils.atomic's shared out_dir policy)


def build_fvd_features(fvd_cfg: Any) -> tuple[Any, str]:
    """The I3D feature extractor named by `fvd.i3d`, or (None, why FVD is skipped)."""
    from md3d.eval.metrics import I3DFeatures

    path = None if fvd_cfg is None else fvd_cfg.get("i3d")
    if not path:
        return None, "FVD skipped: no I3D network given (fvd.i3d=PATH to i3d_torchscript.pt)"
    if not Path(path).is_file():
        if fvd_cfg.get("required", False):
            raise CheckpointError(f"fvd.i3d: no I3D network at {path}")
        return None, f"FVD skipped: no I3D network at {path}"
    return I3DFeatures(path, device=fvd_cfg.get("device", "cpu"), batch_size=int(fvd_cfg.get("batch_size", 4))), ""


def run(cfg: Any) -> Path:
    """Evaluate `cfg.generated` (one or more folders) against `cfg.reference` shards into `cfg.out_dir`."""
    from hydra.utils import instantiate

    out = prepare_out_dir(cfg.out_dir, EVALUATION_KIND, overwrite=bool(cfg.get("overwrite", False)))
    tracker = instantiate(cfg.tracker)
    features, fvd_note = build_fvd_features(cfg.get("fvd"))
    if fvd_note:
        log.warning(fvd_note)
    sources = pipeline.method_sources(cfg.generated)
    fmt = cfg.get("generated_format", "auto")
    generated = {method: pipeline.load_generated(folder, fmt) for method, folder in sources.items()}
    refs = pipeline.load_references(cfg.reference, cfg.get("max_episodes"), bool(cfg.get("allow_partial", False)),
                                    split=cfg.get("split"))
    min_frames = int(cfg.get("min_frames", 2))
    if min_frames < 1:
        raise InputError(f"min_frames: expected an integer >= 1, got {min_frames}")
    cap = float(cfg.get("psnr_cap_db", 100.0))
    progress = bool(cfg.get("progress", True))
    results = []
    if cfg.get("include_reference", True):
        res = pipeline.evaluate_method("reference (tracker floor)", pipeline.reference_as_generated(refs), refs,
                                       tracker, None, cfg.against, str(cfg.reference), cap, progress, min_frames)
        res.fvd_note = ""  # comparing the reference set with itself: FVD is 0 by definition
        results.append(res)
    for method, folder in sources.items():
        res = pipeline.evaluate_method(method, generated[method], refs, tracker, features, cfg.against, folder,
                                       cap, progress, min_frames)
        if features is None:
            res.fvd_note = fvd_note
        results.append(res)
    with atomic_dir(out, kind=EVALUATION_KIND) as tmp:
        write_report(results, tmp, extra={"against": cfg.against, "reference": str(cfg.reference),
                                          "tracker": type(tracker).__name__})
    print(markdown_table([r.summary() for r in results]), end="")
    print(out)
    return out

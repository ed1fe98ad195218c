"""The evaluate.py job: build the tracker and I3D from the config, evaluate every method, write the report."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from md3d.errors import CheckpointError
from md3d.eval import pipeline
from md3d.eval.config import FVDSettings, evaluate_config
from md3d.eval.report import markdown_table, write_report
from md3d.utils.atomic import atomic_dir, prepare_out_dir

log = logging.getLogger(__name__)

EVALUATION_KIND = "evaluation"  # out_dir marker kind (md3d.utils.atomic's shared out_dir policy)


def build_fvd_features(fvd: FVDSettings) -> tuple[Any, str]:
    """The I3D feature extractor named by `fvd.i3d`, or (None, why FVD is skipped)."""
    from md3d.eval.metrics import I3DFeatures

    if not fvd.i3d:
        return None, "FVD skipped: no I3D network given (fvd.i3d=PATH to i3d_torchscript.pt)"
    if not Path(fvd.i3d).is_file():
        if fvd.required:
            raise CheckpointError(f"fvd.i3d: no I3D network at {fvd.i3d}")
        return None, f"FVD skipped: no I3D network at {fvd.i3d}"
    return I3DFeatures(fvd.i3d, device=fvd.device, batch_size=fvd.batch_size), ""


def run(composed: Any) -> Path:
    """Evaluate `generated` (one or more folders) against the `reference` shards into `out_dir`; `composed` is
    conf/evaluate.yaml as composed (typed here, once) or an EvaluateConfig."""
    from hydra.utils import instantiate

    cfg = evaluate_config(composed)
    out = prepare_out_dir(cfg.out_dir, EVALUATION_KIND, overwrite=cfg.overwrite)
    tracker = instantiate(dict(cfg.tracker))
    features, fvd_note = build_fvd_features(cfg.fvd)
    if fvd_note:
        log.warning(fvd_note)
    sources = pipeline.method_sources(cfg.generated)
    generated = {method: pipeline.load_generated(folder, cfg.generated_format) for method, folder in sources.items()}
    refs = pipeline.load_references(cfg.reference, cfg.max_episodes, cfg.allow_partial, split=cfg.split)
    min_frames, cap, progress = cfg.min_frames, cfg.psnr_cap_db, cfg.progress
    results = []
    if cfg.include_reference:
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

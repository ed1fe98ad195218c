"""The `sample.py` command: one job or a batch from the Hydra config, with the timing table at the end."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from md3d.pipeline.inputs import inputs_from_config
from md3d.utils.cli import reports_errors


def check_trajectory_file(cfg: Any) -> None:
    """Fail fast (before any work) on a trajectory file that cannot be read or has the wrong shape."""
    from md3d.pipeline.control import check_trajectory_shape, read_trajectory_file

    if cfg.get("trajectory"):
        check_trajectory_shape(read_trajectory_file(cfg.trajectory)["points"])


def sample_main(cfg: Any) -> Path:
    """Run `cfg` (single job or `batch=`), print the stage timings, and print the output folder last."""
    from omegaconf import OmegaConf

    from md3d.pipeline.generator import LazyGenerator, checkpoint
    from md3d.pipeline.outputs import checked_out_dir
    from md3d.pipeline.timing import StageTimer, print_timings

    cfg.out_dir = checked_out_dir(cfg)
    settings = OmegaConf.to_yaml(cfg, resolve=True)
    if cfg.get("batch"):
        from md3d.pipeline.batch import read_jobs, run_batch

        read_jobs(cfg.batch)  # a malformed jobs file stops here, before any model is loaded
        generators = LazyGenerator(cfg)
        generators.check()
        summary = run_batch(cfg, generators, settings)
        print_timings(summary.timings, title="md3d batch: time per stage (all jobs)")
        print(f"batch: {len(summary.ran)} ran, {len(summary.skipped)} skipped (already done), "
              f"{len(summary.failed)} failed; {summary.num_episodes} episodes in shards", file=sys.stderr)
        print(summary.out_dir.resolve(), flush=True)
        if summary.failed:
            print(f"error: {len(summary.failed)} job(s) failed, reasons in {summary.out_dir / 'failures.jsonl'}",
                  file=sys.stderr)
            raise SystemExit(1)
        return summary.out_dir
    from md3d.pipeline.run import run_job

    inputs = inputs_from_config(cfg)  # bad image / prompt / clicks stop here, before any model is loaded
    if inputs.image_path is None and checkpoint(cfg) is None:
        print(f"note: no trained demo model at {cfg.get('demo_ckpt')} (scripts/train_demo_models.sh makes one): "
              "the demo backbone is random-initialised, so the video is noise; the plan, overlay and "
              "condition show what it was asked to follow", file=sys.stderr)
    check_trajectory_file(cfg)
    generators = LazyGenerator(cfg)
    generators.check()
    result = run_job(cfg, inputs, generators, Path(str(cfg.out_dir)), settings, StageTimer())
    print_timings(result.timings)
    print(result.out_dir.resolve(), flush=True)
    return result.out_dir


main = reports_errors(sample_main)

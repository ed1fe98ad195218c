"""The `sample.py` command: one job or a batch from the Hydra config, with the timing table at the end."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from md3d.pipeline.inputs import inputs_from_config
from md3d.utils.cli import reports_errors

if TYPE_CHECKING:
    from md3d.pipeline.config import SampleConfig


def check_trajectory_file(cfg: SampleConfig) -> None:
    """Fail fast (before any work) on a trajectory file that cannot be read or has the wrong shape."""
    from md3d.pipeline.control import check_trajectory_shape, read_trajectory_file

    if cfg.run.trajectory:
        check_trajectory_shape(read_trajectory_file(cfg.run.trajectory)["points"])


def merge_batch(cfg: SampleConfig) -> Path:
    """`merge=true`: out_dir/manifest.json over the shards of every finished slice (curate.py's merge)."""
    from md3d.data.curation.runner import merge_slices
    from md3d.errors import DataError

    out_dir = Path(str(cfg.output.out_dir))
    try:
        manifest = merge_slices(out_dir, allow_partial=cfg.batch.merge_partial)
    except DataError as exc:  # the curation's message, in sample.py's words
        raise DataError(str(exc).replace("curate.py slice=i", "sample.py batch=JOBS slice=i")) from exc
    total = sum(int(s.get("num_episodes", 0)) for s in manifest.get("splits", {}).values())
    print(f"merged {total} episodes from {manifest.get('generator', {}).get('slices', {}).get('merged')} "
          f"slices into {out_dir / 'manifest.json'}", file=sys.stderr)
    print(out_dir.resolve(), flush=True)
    return out_dir


def sample_main(composed: Any) -> Path:
    """Run the composed conf/sample.yaml (single job or `batch=`) holding the output's lock (md3d.utils.lock:
    a second process into the same out_dir, or batch slice, is refused), the config typed inside it
    (md3d.pipeline.config: a missing or unknown key is one `error:` line); print the stage timings and the
    output folder last. SIGTERM is handled like Ctrl-C: the temporary folder is removed and one line says so."""
    from md3d.pipeline.output_keys import output_target
    from md3d.pipeline.outputs import default_out_dir
    from md3d.utils.cli import interrupt_on_sigterm
    from md3d.utils.lock import output_lock

    typed = dataclasses.is_dataclass(composed)  # a SampleConfig already (tests, benchmarks)
    target = composed if typed else output_target(composed)
    tag = ""
    if target.batch.batch and not target.batch.merge:
        from md3d.pipeline.batch import batch_slice, slice_suffix

        tag = slice_suffix(*batch_slice(target))
    with interrupt_on_sigterm(), output_lock(default_out_dir(target), tag=tag):
        from md3d.pipeline.config import sample_config

        return _sample(composed if typed else sample_config(composed))


def _sample(cfg: SampleConfig) -> Path:
    from md3d.pipeline.generator import LazyGenerator
    from md3d.pipeline.outputs import checked_out_dir
    from md3d.pipeline.timing import StageTimer, print_timings

    cfg = cfg.replace(out_dir=checked_out_dir(cfg))
    settings = cfg.to_yaml()
    if cfg.batch.merge:
        return merge_batch(cfg)
    if cfg.batch.batch:
        from md3d.pipeline.batch import batch_slice, read_jobs, run_batch

        read_jobs(cfg.batch.batch)  # a malformed jobs file or slice stops here, before any model is loaded
        batch_slice(cfg)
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
    from md3d.pipeline.progress import TerminalReporter
    from md3d.pipeline.run import run_job
    from md3d.pipeline.settings import run_warnings

    inputs = inputs_from_config(cfg)  # bad image / prompt / clicks stop here, before any model is loaded
    check_trajectory_file(cfg)
    generators = LazyGenerator(cfg)
    generators.check()
    warnings = run_warnings(cfg, inputs.image_path)
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    result = run_job(cfg, inputs, generators, Path(str(cfg.output.out_dir)), settings, StageTimer(), TerminalReporter(),
                     keep_failed=True)
    print_timings(result.timings)
    for warning in warnings:  # repeated after the table, where the user looks when the run ends
        print(f"warning: {warning}", file=sys.stderr, flush=True)
    print(result.out_dir.resolve(), flush=True)
    return result.out_dir


main = reports_errors(sample_main)

"""The output and batch keys of a run (`OutputConfig`, `BatchSettings`), typed on their own first: sample.py
takes its output's lock from them before the whole config (md3d.pipeline.config) is built, which imports
the model configs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

from md3d.utils.typed import build_dataclass, flat, key_set, plain


@dataclass(frozen=True)
class OutputConfig:
    """Where and how the run's files are written."""

    out_dir: str | None  # None: outputs/sample/<date>_<time>, or outputs/batch/<jobs file name>
    overwrite: bool
    fps: float | None  # None: the export's, else backbone.sampling.fps


@dataclass(frozen=True)
class BatchSettings:
    """`batch=jobs.jsonl` and its slicing and merging."""

    batch: str | None
    slice: int | None
    num_slices: int
    merge: bool
    merge_partial: bool


class HasOutput(Protocol):
    """A run's output and batch keys (an OutputTarget, or the whole SampleConfig)."""

    @property
    def output(self) -> OutputConfig: ...

    @property
    def batch(self) -> BatchSettings: ...


@dataclass(frozen=True)
class OutputTarget:
    """Only the output and batch keys of a composed conf/sample.yaml."""

    output: OutputConfig = flat()
    batch: BatchSettings = flat()


def output_target(composed: Any) -> OutputTarget:
    """The output and batch keys of a composed conf/sample.yaml, typed (the other keys are left for
    md3d.pipeline.config.sample_config)."""
    keys = key_set(OutputTarget)
    return build_dataclass(OutputTarget, {k: v for k, v in plain(composed).items() if k in keys}, "")

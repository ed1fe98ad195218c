"""Train-side data safety: atomic, safely loaded Lightning checkpoints, an appending CSV logger, run folders.

- `AtomicCheckpointIO` writes each checkpoint to a temp file beside its final name (same filesystem, so a
  network mount or /dev/shm never sees a half-written `last.ckpt`), fsyncs and renames it; it loads with
  `weights_only=True` and turns an unreadable or unsafe file into one CheckpointError line.
- `AppendingCSVLogger` keeps the rows of a run that is resumed into the same folder (Lightning's CSVLogger
  deletes them); rows after the checkpoint's step appear again for the resumed steps, later rows last.
- `RunCheckpoint` is Lightning's ModelCheckpoint whose `last.ckpt` always holds the run's final step.
- `check_checkpoint` refuses a `ckpt_path` that is not a torch checkpoint before any model is built.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment

from md3d.errors import CheckpointError

# Test-only fault hook: seconds to pause halfway through writing each checkpoint (so a test can kill mid-save).
SLOW_SAVE_ENV = "MD3D_TEST_SLOW_CHECKPOINT_S"
TRAIN_KIND = "train"


class RunCheckpoint(ModelCheckpoint):
    """ModelCheckpoint whose `last.ckpt` holds the final step. Lightning saves `last` at the end of training
    only when no `last` was saved during the run, so a run stopped by max_steps or max_time between two
    `every_n_train_steps` saves left last.ckpt behind the export, and a resume trained those steps again."""

    def on_train_end(self, trainer: Any, pl_module: Any) -> None:
        if self.save_last and trainer.global_step != self._last_global_step_saved:
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))
        else:
            super().on_train_end(trainer, pl_module)


def check_checkpoint(path: str | os.PathLike, what: str = "ckpt_path") -> Path:
    """Refuse (CheckpointError, one line) a path that is not a file in torch's zip checkpoint format."""
    import zipfile

    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{what}: no checkpoint file {p}")
    if not zipfile.is_zipfile(p):
        raise CheckpointError(f"{what}: {p} is not a torch checkpoint (not a zip archive; truncated, or another "
                              "kind of file)")
    return p


def load_checkpoint_safely(path: str | os.PathLike, map_location: Any = "cpu", what: str = "ckpt_path") -> dict:
    """torch.load with weights_only=True; an unreadable, truncated or unsafe (pickled code) file is one line."""
    import pickle
    import zipfile

    import torch

    p = check_checkpoint(path, what)
    try:
        return torch.load(p, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{what}: {p} is refused: it needs unsafe unpickling (weights_only=True): "
                              f"{first[:200]}") from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile, KeyError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{what}: {p} is not a readable checkpoint ({first[:200]})") from None


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning CheckpointIO: temp file beside the final path, fsync, rename; weights_only loading."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path: Any, storage_options: Any | None = None) -> None:
        """Serialise in memory, write beside `path` (pausing halfway under the test hook), rename into place."""
        import io

        import torch

        from md3d.utils.atomic import atomic_path

        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options")
        buf = io.BytesIO()
        torch.save(checkpoint, buf)
        data = buf.getbuffer()
        pause = float(os.environ.get(SLOW_SAVE_ENV, "0") or 0)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            half = len(data) // 2
            fh.write(data[:half])
            if pause > 0:
                fh.flush()
                time.sleep(pause)
            fh.write(data[half:])

    def load_checkpoint(self, path: Any, map_location: Any = None, weights_only: bool | None = None) -> dict[str, Any]:
        """Load with weights_only=True whatever the caller asks (checkpoints hold tensors and plain data)."""
        return load_checkpoint_safely(path, map_location if map_location is not None else "cpu")


class _AppendingWriter(ExperimentWriter):
    """CSV experiment writer that continues an existing metrics.csv instead of deleting it."""

    def _check_log_dir_exists(self) -> None:
        import csv

        if os.path.isfile(self.metrics_file_path):
            with open(self.metrics_file_path, newline="") as fh:
                self.metrics_keys = list(next(csv.reader(fh), []))

    def _rewrite_with_new_header(self, fieldnames: list[str]) -> None:
        import csv
        import io

        from md3d.utils.atomic import write_text_atomic

        with open(self.metrics_file_path, newline="") as fh:
            rows = list(csv.DictReader(fh))
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=fieldnames)
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(self.metrics_file_path, out.getvalue())


class AppendingCSVLogger(CSVLogger):
    """Lightning's CSVLogger, but a run resumed into the same folder appends to metrics.csv."""

    @property
    @rank_zero_experiment
    def experiment(self) -> ExperimentWriter:
        """The appending experiment writer (created on first use)."""
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _AppendingWriter(log_dir=self.log_dir)
        return self._experiment


def checkpoint_plugins(trainer_cfg: Any) -> list[Any]:
    """The CheckpointIO plugin for `trainer_cfg`: AtomicCheckpointIO, except where the strategy writes its own
    (DeepSpeed, sharded FSDP) or the config already names plugins."""
    if trainer_cfg.get("plugins"):
        return []
    strategy = trainer_cfg.get("strategy")
    target = str(strategy.get("_target_", "")) if hasattr(strategy, "get") else str(strategy or "")
    if "DeepSpeed" in target or "deepspeed" in target:
        return []
    if "FSDP" in target and str(strategy.get("state_dict_type", "full")) == "sharded":
        return []
    return [AtomicCheckpointIO()]


def resumable_checkpoint(run_dir: Path) -> Path | None:
    """The checkpoint a rerun into `run_dir` should resume from: `last.ckpt`, else the newest one; None
    when the run stopped before its first checkpoint."""
    folder = Path(run_dir) / "checkpoints"
    if (folder / "last.ckpt").exists():
        return folder / "last.ckpt"
    found = sorted((p for p in folder.glob("*.ckpt") if not p.name.startswith(".")), key=lambda p: p.stat().st_mtime)
    return found[-1] if found else None


def write_skip_report(run_dir: Path, skipped: int) -> None:
    """Report the unreadable samples skipped in this run: one stderr line and run_dir/skips.json."""
    import json
    import sys

    from md3d.utils.atomic import write_text_atomic

    print(f"data: {skipped} unreadable samples/shards skipped in this run (run folder skips.json)", file=sys.stderr)
    write_text_atomic(run_dir / "skips.json", json.dumps({"skipped": int(skipped)}) + "\n")

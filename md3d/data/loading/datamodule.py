"""The Lightning DataModule: shards -> clips (frame sampling, resize/crop with K) -> training batches."""

from __future__ import annotations

import math
import multiprocessing
import os
from collections.abc import Sequence
from typing import Any

from lightning.pytorch import LightningDataModule

from md3d.data.episodes.shards import DEFAULT_MAX_SKIPS
from md3d.data.loading.clips import ClipTransform, EpisodeStream, ResumableLoader, collate, worker_init
from md3d.errors import InputError

__all__ = ["ClipTransform", "EpisodeDataModule", "EpisodeStream", "ResumableLoader", "collate"]


class EpisodeDataModule(LightningDataModule):
    """Train/val WebDataset shards of episodes as batches of clips (the batch format of COMMON.md).

    `train_shards`/`val_shards` are a shard folder (its `train_split`/`val_split` shards), a glob, a brace
    pattern or a list. Under DDP (or with `resampled=True`) training shards are drawn with replacement and
    every rank yields `epoch_size / world_size` samples per epoch; otherwise ranks and workers split the
    shards. Validation is read whole, in order, by every rank. With `generate` (the arguments of
    `md3d.data.synthetic.world.ensure_synthetic_shards` minus out_dir), `prepare_data` creates a missing
    synthetic shard folder at `train_shards` first (only where no folder with files exists).

    A shard folder must be a complete set (manifest agreeing with its shards) unless `allow_partial`. The
    training loader is resumable mid-epoch (Lightning's stateful-loader protocol, see ResumableLoader); a
    run stops with one line after `max_skips` unreadable samples in a row or an epoch with no sample.
    """

    def __init__(self, train_shards: Any, val_shards: Any = None, image_size: int | Sequence[int] = 64,
                 num_frames: int = 14, stride: int = 1, start_jitter: int = 0, batch_size: int = 2,
                 num_workers: int = 2, persistent_workers: bool = True, pin_memory: bool = False,
                 shuffle_buffer: int = 64, resampled: bool | str = "auto", epoch_size: int | None = None,
                 seed: int = 0, latents_backbone: str | None = None, train_split: str = "train",
                 val_split: str = "val", val_batch_size: int | None = None, generate: dict | None = None,
                 multiprocessing_context: str | None = "forkserver", allow_partial: bool = False,
                 max_skips: int = DEFAULT_MAX_SKIPS) -> None:
        super().__init__()
        if resampled not in (True, False, "auto"):
            raise InputError(f"resampled: expected true, false or auto, got {resampled!r}")
        for name, value, low in (("batch_size", batch_size, 1), ("val_batch_size", val_batch_size or 1, 1),
                                 ("num_workers", num_workers, 0), ("max_skips", max_skips, 1),
                                 ("epoch_size", epoch_size or 1, 1), ("shuffle_buffer", shuffle_buffer, 0)):
            if not isinstance(value, int) or isinstance(value, bool) or value < low:
                raise InputError(f"data.{name}: expected an integer >= {low}, got {value!r}")
        self.allow_partial, self.max_skips = bool(allow_partial), int(max_skips)
        self.train_shards, self.val_shards = train_shards, val_shards
        self.train_split, self.val_split = train_split, val_split
        self.batch_size, self.val_batch_size = int(batch_size), int(val_batch_size or batch_size)
        self.num_workers, self.persistent_workers, self.pin_memory = int(num_workers), persistent_workers, pin_memory
        self.shuffle_buffer, self.resampled, self.epoch_size, self.seed = shuffle_buffer, resampled, epoch_size, seed
        self.generate = dict(generate) if generate else None
        self.multiprocessing_context = multiprocessing_context
        self.train_transform = ClipTransform(image_size, num_frames, stride, start_jitter, seed, latents_backbone)
        self.val_transform = ClipTransform(image_size, num_frames, stride, 0, seed, latents_backbone)
        self.skip_counter = None

    def prepare_data(self) -> None:
        """Create the synthetic shard folder when `generate` is set and it has no manifest yet."""
        if self.generate and isinstance(self.train_shards, (str, os.PathLike)):
            from md3d.data.synthetic.world import ensure_synthetic_shards

            ensure_synthetic_shards(self.train_shards, **self.generate)

    def setup(self, stage: str | None = None) -> None:
        """Check that the shard specs match files (a DataError now, not a wrapped one inside Lightning's
        loader iteration) and create the shared skip counter (corrupt samples skipped in any worker)."""
        from md3d.data.episodes.shards import SkipCounter, resolve_shards

        if stage in (None, "fit"):
            resolve_shards(self.train_shards, self.train_split, self.allow_partial)
        if self.skip_counter is None:
            self.skip_counter = SkipCounter(self.max_skips)

    def instructions(self) -> list[str] | None:
        """Every instruction of the training and validation shards (sorted), or None when a shard cannot be
        read (the reader skips it in training; the list would be incomplete). For text-embedding caches."""
        import tarfile

        from md3d.data.episodes.shards import resolve_shards, shard_instructions

        texts: set[str] = set()
        for spec, split in ((self.train_shards, self.train_split), (self.val_shards, self.val_split)):
            if spec is None:
                continue
            for path in resolve_shards(spec, split, self.allow_partial):
                try:
                    texts |= shard_instructions(path)
                except (OSError, tarfile.TarError, ValueError):
                    return None
        return sorted(texts)

    @property
    def skipped(self) -> int:
        """Corrupt or incomplete samples skipped so far (all workers)."""
        return 0 if self.skip_counter is None else self.skip_counter.count

    def _rank(self) -> tuple[int, int]:
        trainer = getattr(self, "trainer", None)
        if trainer is not None:
            return int(trainer.global_rank), int(trainer.world_size)
        from md3d.data.episodes.shards import current_rank

        return current_rank()

    def _train_epoch_size(self) -> int:
        if self.epoch_size:
            return int(self.epoch_size)
        from md3d.data.episodes.shards import read_manifest

        spec = self.train_shards
        if isinstance(spec, (str, os.PathLike)) and os.path.isdir(spec):
            return int(read_manifest(spec)["counts"].get(self.train_split, 0))
        raise InputError("epoch_size: give the samples per epoch (needed for resampled shards without a manifest)")

    def _loader(self, dataset: Any, batch_size: int, resumable: bool = False) -> Any:
        import torch

        workers = self.num_workers
        ctx = self.multiprocessing_context if workers > 0 else None
        if ctx == "forkserver":
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["md3d.data.loading.clips"])  # workers fork from a server that has torch loaded
        cls = ResumableLoader if resumable else torch.utils.data.DataLoader
        return cls(
            dataset, batch_size=batch_size, num_workers=workers, collate_fn=collate, pin_memory=self.pin_memory,
            persistent_workers=bool(self.persistent_workers and workers > 0), worker_init_fn=worker_init,
            prefetch_factor=2 if workers > 0 else None,
            multiprocessing_context=ctx,
        )

    def train_dataloader(self) -> Any:
        """Shuffled clips; resampled with a fixed epoch length under DDP."""
        self.setup()
        rank, world = self._rank()
        resampled = world > 1 if self.resampled == "auto" else bool(self.resampled)
        per_worker = None
        if resampled:
            per_rank = math.ceil(self._train_epoch_size() / world)
            per_worker = max(1, math.ceil(per_rank / max(1, self.num_workers)))
        ds = EpisodeStream(shards=self.train_shards, split=self.train_split, transform=self.train_transform,
                           shuffle_shards=True, shuffle_buffer=self.shuffle_buffer, resampled=resampled,
                           epoch_size=per_worker, seed=self.seed + rank, counter=self.skip_counter,
                           rank=(rank, world), allow_partial=self.allow_partial)
        return self._loader(ds, self.batch_size, resumable=True)

    def val_dataloader(self) -> Any:
        """Validation clips in order, the same on every rank; no loader without val shards."""
        from md3d.data.episodes.shards import resolve_shards

        if self.val_shards is None or not resolve_shards(self.val_shards, self.val_split, self.allow_partial):
            return []
        self.setup()
        ds = EpisodeStream(shards=self.val_shards, split=self.val_split, transform=self.val_transform,
                           seed=self.seed, counter=self.skip_counter, split_nodes=False,
                           allow_partial=self.allow_partial)
        return self._loader(ds, self.val_batch_size)

"""Clips for training: frame sampling, resize/crop with K, collation, and the worker-side episode stream."""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from md3d.data.episodes.schema import Episode
from md3d.errors import DataError, InputError, Md3dError

# Batches Lightning's training fetcher holds ahead of the one being trained on (its prefetch_batches=1).
LIGHTNING_PREFETCH = 1


class EpisodeStream(torch.utils.data.IterableDataset):
    """A picklable IterableDataset that builds `md3d.data.episodes.shards.episode_pipeline(**kwargs)` in each worker.

    Loader workers must not be forked from a process that has used FFmpeg (a forked worker can hang in it
    once the parent has encoded videos, e.g. after generating synthetic shards): use the "forkserver" or
    "spawn" context, which need a picklable dataset, which a built WebDataset pipeline is not.
    """

    def __init__(self, **kwargs: Any) -> None:
        from md3d.data.episodes.shards import current_rank

        super().__init__()
        kwargs.setdefault("rank", current_rank())  # read here: workers may not see the launcher's rank
        self.kwargs = kwargs
        self.epoch = 0

    def __iter__(self) -> Any:
        """A fresh pipeline per pass; each pass (epoch, with persistent workers) reshuffles with a new seed."""
        from md3d.data.episodes.shards import episode_pipeline

        kwargs = dict(self.kwargs, seed=int(self.kwargs.get("seed", 0)) + 1_000_003 * self.epoch)
        transform = kwargs.get("transform")
        if isinstance(transform, ClipTransform):  # jitter draws depend on (pass, position), not on history
            kwargs["transform"] = transform.for_pass(self.epoch)
        self.epoch += 1
        return iter(episode_pipeline(**kwargs))


class ResumableLoader(torch.utils.data.DataLoader):
    """A DataLoader with a sample cursor: Lightning's stateful-loader protocol (`state_dict`/`load_state_dict`)
    saves the pass (epoch of the stream) and the batches consumed in it with every checkpoint, and a resumed
    run replays the same seeded pass, dropping those batches, so training continues exactly where it stopped.

    It also turns a pass that yields no batch into one DataError line (all shards unreadable) and unwraps an
    md3d error raised in a loader worker back into one line."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._pass, self._position, self._exhausted = 0, 0, False
        self._resume: tuple[int, int] | None = None

    def state_dict(self) -> dict[str, Any]:
        """Where the stream stands: the current pass and the batches the trainer has consumed from it."""
        held = 0 if self._exhausted else LIGHTNING_PREFETCH
        return {"pass": max(self._pass - 1, 0), "batches": max(self._position - held, 0), "done": self._exhausted,
                "format": "md3d.ResumableLoader/1"}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Resume: the next pass is the saved one without its consumed batches (or the next one if it ended)."""
        done = bool(state.get("done"))
        self._resume = (int(state["pass"]) + (1 if done else 0), 0 if done else int(state["batches"]))

    def __iter__(self) -> Any:
        """One pass over the stream, starting at the resume cursor when one was loaded."""
        pass_index, skip = self._resume or (self._pass, 0)
        self._resume = None
        self._pass, self._position, self._exhausted = pass_index + 1, 0, False
        if hasattr(self.dataset, "epoch"):
            self.dataset.epoch = pass_index  # reaches fresh (non-persistent or first-pass) workers
        return self._batches(skip)

    def _batches(self, skip: int) -> Any:
        n = 0
        try:
            for batch in super().__iter__():
                n += 1
                self._position = n
                if n > skip:
                    yield batch
        except Md3dError as exc:
            raise unwrap_worker_error(exc) from None
        self._exhausted = True
        if n == 0:
            counter = getattr(self.dataset, "kwargs", {}).get("counter")
            skipped = getattr(counter, "count", 0)
            raise DataError(f"data: the training shards yielded no readable sample in a whole pass "
                            f"({skipped} unreadable samples/shards skipped)")


def unwrap_worker_error(exc: Md3dError) -> Md3dError:
    """An md3d error re-raised from a DataLoader worker (its message is a traceback) as its own one line."""
    from md3d.utils.cli import md3d_error_line

    return exc if "Original Traceback" not in str(exc) else type(exc)(md3d_error_line(exc))


def frame_indices(num_available: int, num_frames: int, stride: int = 1, start: int = 0) -> tuple[np.ndarray, int]:
    """Indices of a clip of `num_frames` every `stride` frames from `start`, and the stride actually used.

    A too-short episode first gets a smaller stride, then (shorter than num_frames) its last frame repeated.
    """
    stride = max(1, min(int(stride), (num_available - 1) // max(num_frames - 1, 1) or 1))
    idx = start + stride * np.arange(num_frames)
    return np.minimum(idx, num_available - 1), stride


class ClipTransform:
    """Episode -> one training sample dict at the model resolution (picklable; runs in loader workers).

    Frames are resized so the image covers (height, width), then centre-cropped; K follows both steps.
    `start_jitter` > 0 starts a training clip up to that many frames late, but never after the grasp, so
    the first-frame object mask still marks the object where it stands.
    """

    def __init__(self, image_size: int | Sequence[int], num_frames: int = 14, stride: int = 1,
                 start_jitter: int = 0, seed: int = 0, latents_backbone: str | None = None) -> None:
        from md3d.data.synthetic.scene_gen import image_size_pair

        self.size = image_size_pair(image_size)
        if num_frames < 1 or stride < 1 or start_jitter < 0:
            raise InputError(f"clip: need num_frames >= 1, stride >= 1, start_jitter >= 0, got "
                             f"{num_frames}, {stride}, {start_jitter}")
        self.num_frames, self.stride, self.start_jitter = int(num_frames), int(stride), int(start_jitter)
        self.seed, self.latents_backbone = int(seed), latents_backbone
        self._calls, self._pass = 0, 0

    def for_pass(self, index: int) -> ClipTransform:
        """A copy whose jitter draws start afresh for pass `index` (so a replayed pass draws the same)."""
        import copy

        out = copy.copy(self)
        out._calls, out._pass = 0, int(index)
        return out

    def _start(self, ep: Episode, stride: int) -> int:
        if self.start_jitter == 0:
            return 0
        slack = ep.num_frames - 1 - stride * (self.num_frames - 1)
        limit = min(self.start_jitter, slack, max(int(ep.meta.get("grasp_frame", 0)) - 1, 0))
        if limit <= 0:
            return 0
        self._calls += 1
        rng = np.random.default_rng([self.seed, zlib.crc32(ep.key.encode()), self._pass, self._calls])
        return int(rng.integers(0, limit + 1))

    def __call__(self, ep: Episode) -> dict[str, Any]:
        """Sample a clip from the episode and return tensors at the model resolution."""
        import torch.nn.functional as F

        from md3d.geometry import crop_intrinsics, scale_intrinsics

        _, stride = frame_indices(ep.num_frames, self.num_frames, self.stride)
        idx, stride = frame_indices(ep.num_frames, self.num_frames, stride, self._start(ep, stride))
        h, w = ep.frames.shape[1:3]
        oh, ow = self.size
        scale = max(oh / h, ow / w)
        rh, rw = max(oh, round(h * scale)), max(ow, round(w * scale))
        y0, x0 = (rh - oh) // 2, (rw - ow) // 2
        frames = torch.from_numpy(np.ascontiguousarray(ep.frames[idx])).permute(0, 3, 1, 2).float()
        if (rh, rw) != (h, w):
            frames = F.interpolate(frames, size=(rh, rw), mode="bilinear", antialias=True, align_corners=False)
        frames = frames[:, :, y0:y0 + oh, x0:x0 + ow].div(127.5).sub(1.0).clamp(-1.0, 1.0)
        mask = torch.from_numpy(ep.mask.astype(np.float32))[None, None]
        if (rh, rw) != (h, w):
            mask = F.interpolate(mask, size=(rh, rw), mode="bilinear", antialias=True, align_corners=False)
        mask = (mask[0, 0, y0:y0 + oh, x0:x0 + ow] > 0.5).float()
        K = crop_intrinsics(scale_intrinsics(ep.K, rw / w, rh / h), x0, y0)
        sample = {
            "frames": frames.contiguous(),
            "gripper": torch.from_numpy(ep.gripper[idx]),
            "object": torch.from_numpy(ep.object[idx]),
            "closed": torch.from_numpy(ep.closed[idx]),
            "mask": mask,
            "K": torch.from_numpy(K.astype(np.float32)),
            "object_radius": torch.tensor(float(ep.meta["object_radius"])),
            "gripper_radius": torch.tensor(float(ep.meta["gripper_radius"])),
            "fps": torch.tensor(float(ep.meta["fps"]) / stride),
            "instruction": ep.instruction,
            "key": ep.key,
        }
        if self.latents_backbone:
            lat = ep.latents.get(self.latents_backbone)
            if lat is None:
                raise InputError(f"{ep.key}: no latents.{self.latents_backbone}.npy in the shard")
            lat = lat[idx] if lat.shape[0] == ep.num_frames else lat  # per-frame latents follow the clip
            sample["latents"] = torch.from_numpy(np.ascontiguousarray(lat))
        return sample


def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack per-sample tensors into the batch dict; strings become lists."""
    out: dict[str, Any] = {}
    for k in samples[0]:
        vals = [s[k] for s in samples]
        out[k] = vals if isinstance(vals[0], str) else torch.stack(vals)
    return out


def worker_init(_: int) -> None:
    """DataLoader worker init: one torch thread per worker (the workers are the parallelism)."""
    torch.set_num_threads(1)

"""WebDataset shards of episodes: encode/decode samples, atomic seeded-shuffle writer, manifest, robust reader."""

from __future__ import annotations

import glob
import io
import itertools
import json
import logging
import multiprocessing
import os
import random
import tarfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from md3d.data.episodes.schema import SCHEMA_VERSION, Episode
from md3d.errors import DataError, InputError
from md3d.utils.atomic import atomic_path, write_text_atomic

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
REQUIRED_MEMBERS = ("video.mp4", "gripper.npy", "object.npy", "closed.npy", "mask.png", "k.npy", "meta.json")
DEFAULT_MAX_BYTES = 256 * 2**20
DEFAULT_MAX_COUNT = 1000
LATENT_PREFIX = "latents."


# ----------------------------------------------------------------------------------------- sample codec
def _npy_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _npy_load(data: bytes, name: str) -> np.ndarray:
    try:
        return np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise DataError(f"{name}: not a valid .npy ({exc})") from exc


def _png_bytes(mask: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.where(mask, 255, 0).astype(np.uint8)).save(buf, format="PNG")
    return buf.getvalue()


def _png_mask(data: bytes) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(io.BytesIO(data)) as im:
            return np.asarray(im.convert("L")) > 127
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise DataError(f"mask.png: not a readable PNG ({exc})") from exc


def episode_to_sample(ep: Episode) -> dict[str, Any]:
    """Encode an episode as a WebDataset sample dict: `__key__` plus the episode schema's members as bytes."""
    from md3d.io.video import encode_video

    ep.validate()
    sample: dict[str, Any] = {
        "__key__": ep.key,
        "video.mp4": encode_video(ep.frames, fps=float(ep.meta["fps"])),
        "gripper.npy": _npy_bytes(ep.gripper.astype(np.float32)),
        "object.npy": _npy_bytes(ep.object.astype(np.float32)),
        "closed.npy": _npy_bytes(ep.closed.astype(np.uint8)),
        "mask.png": _png_bytes(ep.mask),
        "K.npy": _npy_bytes(ep.K.astype(np.float32)),
        "meta.json": json.dumps(ep.meta, sort_keys=True).encode("utf-8"),
    }
    for backbone, lat in sorted(ep.latents.items()):
        if "." in backbone or backbone != backbone.lower():
            raise DataError(f"{ep.key}: latent backbone name {backbone!r} must be lower case without dots")
        sample[f"{LATENT_PREFIX}{backbone}.npy"] = _npy_bytes(np.asarray(lat))
    return sample


def sample_to_episode(sample: dict[str, Any], decode_frames: bool = True) -> Episode:
    """Decode a sample dict (bytes members) into an Episode; raises DataError on a missing or corrupt member.

    With `decode_frames=False` the video is not decoded and `frames` is a (T, H, W, 3) zero array of the
    size meta.json records (cheap label-only reads).
    """
    from md3d.io.video import decode_video

    key = str(sample.get("__key__", "?"))
    # WebDataset lower-cases member extensions ("K.npy" arrives as "k.npy"): look members up case-blind.
    sample = {k if k.startswith("__") else k.lower(): v for k, v in sample.items()}
    missing = [m for m in REQUIRED_MEMBERS if m not in sample]
    if missing:
        raise DataError(f"{key}: sample lacks {', '.join(m.replace('k.npy', 'K.npy') for m in missing)}")
    try:
        meta = json.loads(bytes(sample["meta.json"]).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DataError(f"{key}: meta.json is not valid JSON ({exc})") from exc
    if not isinstance(meta, dict):
        raise DataError(f"{key}: meta.json must hold an object")
    from md3d.utils.trust import refuse_code

    refuse_code(meta, f"{key}: meta.json", DataError)  # shards are passed around: their labels are data
    gripper = _npy_load(sample["gripper.npy"], f"{key}: gripper.npy")
    if decode_frames:
        frames = decode_video(bytes(sample["video.mp4"]))
    else:
        h, w = meta.get("image_size", (1, 1))
        frames = np.zeros((len(gripper), int(h), int(w), 3), np.uint8)
    latents = {
        name[len(LATENT_PREFIX):-len(".npy")]: _npy_load(data, f"{key}: {name}")
        for name, data in sample.items() if name.startswith(LATENT_PREFIX) and name.endswith(".npy")
    }
    return Episode(
        key=key,
        frames=frames,
        gripper=gripper,
        object=_npy_load(sample["object.npy"], f"{key}: object.npy"),
        closed=_npy_load(sample["closed.npy"], f"{key}: closed.npy"),
        mask=_png_mask(sample["mask.png"]),
        K=_npy_load(sample["k.npy"], f"{key}: K.npy"),
        meta=meta,
        latents=latents,
    )


# ----------------------------------------------------------------------------------------- writing
def _sample_size(sample: dict[str, Any]) -> int:
    return sum(len(v) + 1024 for k, v in sample.items() if not k.startswith("__"))


class ShardWriter:
    """Streams samples into `{split}-%06d.tar` shards (count and byte limits), each written atomically.

    Samples pass through a seeded shuffle buffer of `shuffle_buffer` encoded samples (the whole split when
    it fits), so the shards are shuffled without holding decoded videos in memory. Tar headers carry no
    time stamps or owners, so equal inputs give byte-identical shards.
    """

    def __init__(self, out_dir: str | os.PathLike, split: str = "train", max_count: int = DEFAULT_MAX_COUNT,
                 max_bytes: int = DEFAULT_MAX_BYTES, shuffle_seed: int | None = 0,
                 shuffle_buffer: int = 4096) -> None:
        if not split or any(c in split for c in "/.-"):
            raise InputError(f"split: expected a plain name like 'train', got {split!r}")
        if max_count < 1 or max_bytes < 1:
            raise InputError(f"shard limits: max_count and max_bytes must be >= 1, got {max_count}, {max_bytes}")
        self.out_dir, self.split = Path(out_dir), split
        self.max_count, self.max_bytes = int(max_count), int(max_bytes)
        self.rng = random.Random(shuffle_seed) if shuffle_seed is not None else None
        self.buffer_size = max(1, int(shuffle_buffer))
        self._buffer: list[dict[str, Any]] = []
        self._pending: list[dict[str, Any]] = []
        self._pending_bytes = 0
        self.shards: list[dict[str, Any]] = []
        self.keys: list[str] = []
        self._seen: set[str] = set()
        self.out_dir.mkdir(parents=True, exist_ok=True)

    def write(self, item: Episode | dict[str, Any]) -> None:
        """Add one episode (or an already-encoded sample dict)."""
        sample = episode_to_sample(item) if isinstance(item, Episode) else item
        key = sample["__key__"]
        if key in self._seen:
            raise DataError(f"duplicate episode key {key!r} in split {self.split!r}")
        self._seen.add(key)
        if self.rng is None:
            self._emit(sample)
            return
        self._buffer.append(sample)
        if len(self._buffer) >= self.buffer_size:
            self._emit(self._buffer.pop(self.rng.randrange(len(self._buffer))))

    def _emit(self, sample: dict[str, Any]) -> None:
        size = _sample_size(sample)
        if self._pending and (len(self._pending) >= self.max_count or self._pending_bytes + size > self.max_bytes):
            self._flush()
        self._pending.append(sample)
        self._pending_bytes += size

    def _flush(self) -> None:
        if not self._pending:
            return
        name = f"{self.split}-{len(self.shards):06d}.tar"
        with atomic_path(self.out_dir / name) as tmp, tarfile.open(tmp, "w", format=tarfile.USTAR_FORMAT) as tar:
            for sample in self._pending:
                for member in sorted(k for k in sample if not k.startswith("__")):
                    data = sample[member]
                    info = tarfile.TarInfo(f"{sample['__key__']}.{member}")
                    info.size, info.mode, info.mtime = len(data), 0o644, 0
                    tar.addfile(info, io.BytesIO(data))
        self.shards.append({"name": name, "count": len(self._pending), "bytes": (self.out_dir / name).stat().st_size})
        self.keys += [s["__key__"] for s in self._pending]
        self._pending, self._pending_bytes = [], 0

    def close(self) -> dict[str, Any]:
        """Flush everything, remove this split's shards of an earlier run (those its manifest lists; nothing
        else is touched), return the split summary."""
        if self.rng is not None:
            self.rng.shuffle(self._buffer)
        for sample in self._buffer:
            self._emit(sample)
        self._buffer = []
        self._flush()
        fresh = {s["name"] for s in self.shards}
        for name in sorted(_manifest_shard_names(self.out_dir, self.split) - fresh):
            (self.out_dir / name).unlink(missing_ok=True)  # md3d's own earlier shards (listed in its manifest)
        return {"num_episodes": len(self.keys), "shards": self.shards, "keys": self.keys}

    def __enter__(self) -> ShardWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        if exc[0] is None:
            self.close()


def _manifest_shard_names(folder: Path, split: str) -> set[str]:
    """Names of the `split` shards an existing manifest in `folder` lists (empty without one)."""
    if not (folder / MANIFEST).is_file():
        return set()
    try:
        splits = read_manifest(folder).get("splits", {})
    except DataError:
        return set()
    return {sh["name"] for sh in splits.get(split, {}).get("shards", []) if "/" not in sh["name"]}


def write_manifest(out_dir: str | os.PathLike, splits: dict[str, dict[str, Any]],
                   generator: dict[str, Any] | None = None, merge: bool = True) -> dict[str, Any]:
    """Write `manifest.json` atomically (last, so its presence marks a complete dataset); merge other splits."""
    path = Path(out_dir) / MANIFEST
    manifest: dict[str, Any] = {"schema_version": SCHEMA_VERSION, "splits": {}, "generator": {}}
    if merge and path.is_file():
        old = read_manifest(out_dir)
        manifest["splits"].update(old.get("splits", {}))
        manifest["generator"].update(old.get("generator", {}))
    manifest["splits"].update(splits)
    manifest["generator"].update(generator or {})
    manifest["counts"] = {s: v["num_episodes"] for s, v in sorted(manifest["splits"].items())}
    write_text_atomic(path, json.dumps(manifest, indent=1, sort_keys=True, default=_json_default) + "\n")
    return manifest


def _json_default(o: object) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def read_manifest(out_dir: str | os.PathLike) -> dict[str, Any]:
    """Load `manifest.json` from a shard folder; raises DataError when absent or unreadable."""
    path = Path(out_dir) / MANIFEST
    if not path.is_file():
        raise DataError(f"{path}: no manifest (the shard folder is missing or was not written completely)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(f"{path}: corrupt manifest ({exc})") from exc


def write_shards(episodes: Iterable[Episode], out_dir: str | os.PathLike, split: str = "train",
                 max_count: int = DEFAULT_MAX_COUNT, max_bytes: int = DEFAULT_MAX_BYTES,
                 shuffle_seed: int | None = 0, generator: dict[str, Any] | None = None,
                 shuffle_buffer: int = 4096) -> dict[str, Any]:
    """Write episodes as shuffled `{split}-%06d.tar` shards in out_dir, then the manifest; return the manifest."""
    with ShardWriter(out_dir, split, max_count, max_bytes, shuffle_seed, shuffle_buffer) as writer:
        for ep in episodes:
            writer.write(ep)
    summary = writer.close()
    return write_manifest(out_dir, {split: summary}, generator)


# ----------------------------------------------------------------------------------------- reading
def resolve_shards(spec: str | os.PathLike | Sequence[str | os.PathLike], split: str | None = None,
                   allow_partial: bool = False) -> list[str]:
    """Expand a shard spec to a sorted list of tar paths.

    `spec` is a folder (its manifest's shards of `split`), a glob, a brace pattern
    (`train-{000000..000009}.tar`), a single tar, or a list of any of these. A folder must be a complete
    shard set: its manifest present and agreeing with the shards on disk (DataError otherwise, one line);
    `allow_partial=True` reads whatever `{split}-*.tar` it holds instead.
    """
    import braceexpand

    if not isinstance(spec, (str, os.PathLike)) and hasattr(spec, "__iter__"):  # list, tuple, Hydra ListConfig
        return [p for s in spec for p in resolve_shards(s, split, allow_partial)]
    spec = str(spec)
    p = Path(spec)
    if p.is_dir():
        return _folder_shards(p, split, allow_partial)
    out: list[str] = []
    for pat in braceexpand.braceexpand(spec):
        out += sorted(glob.glob(pat)) if glob.has_magic(pat) else ([pat] if Path(pat).is_file() else [])
    if not out:
        raise DataError(f"shards: nothing matches {spec!r}")
    return out


def _folder_shards(folder: Path, split: str | None, allow_partial: bool) -> list[str]:
    """The shards of a shard folder, checked against its manifest (see resolve_shards)."""
    on_disk = sorted(x for x in folder.glob(f"{split or '*'}-[0-9]*.tar") if not x.name.startswith("."))
    hint = "pass allow_partial=true (data.allow_partial=true) to read it anyway"
    if not (folder / MANIFEST).is_file():
        if allow_partial:
            return [str(x) for x in on_disk]
        if not on_disk:
            raise DataError(f"shards: {folder} holds no shards and no manifest.json (an empty shard folder)")
        raise DataError(f"shards: {folder} has {len(on_disk)} shards but no manifest.json, so the set is "
                        f"incomplete (an interrupted curation?); {hint}")
    splits = read_manifest(folder).get("splits", {})
    listed = [sh for k, v in sorted(splits.items()) if split in (None, k) for sh in v.get("shards", [])]
    if allow_partial:
        return [str(folder / sh["name"]) for sh in listed if (folder / sh["name"]).is_file()]
    problems = [f"{sh['name']} missing" for sh in listed if not (folder / sh["name"]).is_file()]
    problems += [f"{sh['name']} has {(folder / sh['name']).stat().st_size} bytes, manifest says {sh['bytes']}"
                 for sh in listed if (folder / sh["name"]).is_file() and "bytes" in sh
                 and (folder / sh["name"]).stat().st_size != int(sh["bytes"])]
    names = {sh["name"] for sh in listed}
    problems += [f"{x.name} not in the manifest" for x in on_disk if x.name not in names]
    if problems:
        raise DataError(f"shards: {folder}: manifest.json disagrees with the shards ({'; '.join(problems[:3])}"
                        f"{'; ...' if len(problems) > 3 else ''}); {hint}")
    return [str(folder / sh["name"]) for sh in listed]


DEFAULT_MAX_SKIPS = 1000
MAX_SKIP_WARNINGS = 10


class SkipCounter:
    """Counts skipped corrupt samples/shards across DataLoader worker processes (shared integers), and stops
    the run (DataError) after `max_skips` skips in a row with no readable sample in between.

    Only the first MAX_SKIP_WARNINGS skips of a process are logged; the rest are counted (the total is
    reported at the end of a run)."""

    def __init__(self, max_skips: int = DEFAULT_MAX_SKIPS) -> None:
        if int(max_skips) < 1:
            raise InputError(f"max_skips: expected >= 1, got {max_skips}")
        ctx = multiprocessing.get_context("spawn")
        self.max_skips = int(max_skips)
        self._value = ctx.Value("l", 0)
        self._run = ctx.Value("l", 0)  # skips since the last readable sample
        self._warned = 0

    @property
    def count(self) -> int:
        """Samples (or shard read errors) skipped so far, over all processes."""
        return int(self._value.value)

    def reset(self) -> None:
        """Set the counts back to zero."""
        with self._value.get_lock():
            self._value.value = 0
            self._run.value = 0

    def ok(self) -> None:
        """A sample was read: the run of consecutive skips ends."""
        if self._run.value:
            with self._value.get_lock():
                self._run.value = 0

    def __call__(self, exc: BaseException) -> bool:
        """WebDataset handler: count, warn (the first few), continue; DataError after max_skips in a row."""
        with self._value.get_lock():
            self._value.value += 1
            self._run.value += 1
            run = int(self._run.value)
        if run >= self.max_skips:
            raise DataError(f"data: {run} samples/shards in a row were unreadable, stopping (limit "
                            f"data.max_skips={self.max_skips}); last: {str(exc).splitlines()[0]}")
        self._warned += 1
        if self._warned <= MAX_SKIP_WARNINGS:
            more = "; further skips are counted, not shown" if self._warned == MAX_SKIP_WARNINGS else ""
            log.warning("skipping corrupt sample: %s%s", exc, more)
            import warnings

            warnings.warn(f"md3d.data: skipping corrupt sample ({exc}){more}", stacklevel=2)
        return True


class _DecodeStage:
    """Pipeline stage: sample dicts -> episodes (or transform(episode)); bad samples are counted, not raised."""

    def __init__(self, transform: Callable[[Episode], Any] | None, counter: SkipCounter, decode_frames: bool) -> None:
        self.transform, self.counter, self.decode_frames = transform, counter, decode_frames

    def __call__(self, src: Iterable[dict]) -> Iterator[Any]:
        for sample in src:
            try:
                ep = sample_to_episode(sample, self.decode_frames)
                out = ep if self.transform is None else self.transform(ep)
            except (DataError, ValueError, KeyError, OSError) as exc:
                self.counter(DataError(f"{sample.get('__key__', '?')} from {sample.get('__url__', '?')}: {exc}"))
                continue
            self.counter.ok()
            yield out


class NodeSplit:
    """WebDataset node splitter with the rank fixed when the pipeline is made (picklable, for spawned workers).

    `webdataset.split_by_node` asks torch.distributed or the environment inside the worker process, where
    spawned or forkserver workers see neither the process group nor the launcher's current environment.
    """

    def __init__(self, rank: int = 0, world_size: int = 1) -> None:
        if not 0 <= rank < world_size:
            raise InputError(f"rank/world_size: expected 0 <= rank < world_size, got {rank}, {world_size}")
        self.rank, self.world_size = int(rank), int(world_size)

    def __call__(self, src: Iterable[Any]) -> Iterator[Any]:
        yield from itertools.islice(src, self.rank, None, self.world_size)


def current_rank() -> tuple[int, int]:
    """(rank, world size) of this process from torch.distributed or the RANK/WORLD_SIZE environment."""
    from webdataset.utils import pytorch_worker_info

    rank, world, _, _ = pytorch_worker_info()
    return rank, world


def episode_pipeline(shards: str | os.PathLike | Sequence, split: str | None = None,
                     transform: Callable[[Episode], Any] | None = None, shuffle_shards: bool = False,
                     shuffle_buffer: int = 0, resampled: bool = False, epoch_size: int | None = None,
                     seed: int = 0, counter: SkipCounter | None = None, decode_frames: bool = True,
                     split_nodes: bool = True, rank: tuple[int, int] | None = None,
                     allow_partial: bool = False):  # noqa: ANN201
    """A WebDataset pipeline yielding decoded episodes (or `transform(episode)`), split by node and worker.

    Corrupt or incomplete samples (and unreadable shards) are skipped with a warning and counted in
    `counter`. `resampled=True` draws shards with replacement (use it under DDP so every rank gets data)
    and then needs `epoch_size`, the samples each worker yields per epoch. `split_nodes=False` gives every
    rank all shards (validation). `rank=(rank, world_size)` fixes the node split (default: this process's,
    read now, so the pipeline can be shipped to spawned loader workers). A shard folder must be complete
    (see resolve_shards) unless `allow_partial`.
    """
    import webdataset as wds

    urls = resolve_shards(shards, split, allow_partial)
    if not urls:
        raise DataError(f"shards: {shards} has no {split or 'any'} shards")
    counter = counter or SkipCounter()
    if resampled and not epoch_size:
        raise InputError("epoch_size: resampled shards are infinite; give the samples per worker per epoch")
    ds = wds.WebDataset(
        urls, handler=counter, resampled=resampled,
        shardshuffle=(len(urls) if shuffle_shards else False) if not resampled else False,
        nodesplitter=NodeSplit(*(rank or current_rank())) if split_nodes else NodeSplit(), workersplitter=wds.split_by_worker,
        empty_check=False, seed=seed, detshuffle=True,
    )
    if shuffle_buffer > 0:
        ds = ds.shuffle(shuffle_buffer, seed=seed)
    ds = ds.compose(_DecodeStage(transform, counter, decode_frames))
    if epoch_size:
        ds = ds.with_epoch(int(epoch_size))
    ds.skip_counter = counter
    return ds


def read_episodes(spec: str | os.PathLike | Sequence, split: str | None = None,
                  counter: SkipCounter | None = None, decode_frames: bool = True,
                  allow_partial: bool = False) -> Iterator[Episode]:
    """Iterate the episodes of shards in order (no shuffling), skipping and counting corrupt samples."""
    yield from episode_pipeline(spec, split, counter=counter, decode_frames=decode_frames,
                                allow_partial=allow_partial)


def shard_instructions(path: str | os.PathLike) -> set[str]:
    """The instructions of a shard's episodes, read from their meta.json members alone (tarfile seeks over
    the videos); OSError / tarfile.TarError / ValueError when the shard cannot be read."""
    import tarfile

    texts: set[str] = set()
    with tarfile.open(path, "r:") as tar:
        for member in tar:
            if member.isfile() and member.name.endswith(".meta.json"):
                handle = tar.extractfile(member)
                meta = json.loads(handle.read()) if handle is not None else {}
                if isinstance(meta, dict) and isinstance(meta.get("instruction"), str):
                    texts.add(meta["instruction"])
    return texts

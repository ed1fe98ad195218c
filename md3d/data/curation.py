"""Curation runner: source -> (labelling stages) -> train/val WebDataset shards + manifest + summary table.

Extending (the Bridge curation issue): a new source is a class implementing `md3d.data.sources.EpisodeSource`
plus `conf/source/<name>.yaml` with its `_target_`. Labelling (perception, trackers) plugs in as `stages`:
callables `Episode -> Episode | None` applied in order in whichever process produces the episode (None
drops it, counted as `dropped`); `run_curation` builds them from `cfg.stages` (a list of `_target_`
configs) when present. Dry runs, explicit slices (`slice_index`/`num_slices` for array jobs) and merging
slice outputs are the natural next switches on `run_curation`; `curate` already takes the slice, and the
manifest is merged per split by `write_manifest`.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import queue
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from md3d.data.episode import Episode
from md3d.data.shards import (
    DEFAULT_MAX_BYTES,
    DEFAULT_MAX_COUNT,
    ShardWriter,
    episode_to_sample,
    write_manifest,
)
from md3d.errors import DataError, InputError

log = logging.getLogger(__name__)

Stage = Callable[[Episode], "Episode | None"]


def split_of(index: int, val_fraction: float) -> str:
    """'val' for an evenly spread `val_fraction` of stream positions, else 'train' (exact counts)."""
    return "val" if math.floor((index + 1) * val_fraction) > math.floor(index * val_fraction) else "train"


def _apply(ep: Episode, stages: Sequence[Stage]) -> Episode | None:
    for stage in stages:
        ep = stage(ep)
        if ep is None:
            return None
    return ep


def _slice_worker(source: Any, stages: Sequence[Stage], k: int, n: int, slice_index: int, num_slices: int,
                  out: Any) -> None:
    """Worker process: produce sub-slice k of n of the slice, encoded, into its own queue."""
    try:
        for ep in source.iter_episodes(slice_index + k * num_slices, num_slices * n):
            ep = _apply(ep, stages)
            out.put(("ok", None if ep is None else episode_to_sample(ep)))
        out.put(("done", None))
    except BaseException as exc:  # noqa: BLE001 - forwarded to the parent with its traceback
        out.put(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))


def iter_samples(source: Any, stages: Sequence[Stage] = (), workers: int = 1, slice_index: int = 0,
                 num_slices: int = 1) -> Iterator[dict[str, Any] | None]:
    """Encoded samples of one slice in the source's order (None for dropped ones), from `workers` processes.

    Worker k takes every workers-th episode and the parent reads them round-robin, so the order, and with
    it the shards, is the same for any number of workers.
    """
    if workers <= 1:
        for ep in source.iter_episodes(slice_index, num_slices):
            ep = _apply(ep, stages)
            yield None if ep is None else episode_to_sample(ep)
        return
    ctx = multiprocessing.get_context("spawn")
    queues = [ctx.Queue(maxsize=4) for _ in range(workers)]
    procs = [ctx.Process(target=_slice_worker, args=(source, stages, k, workers, slice_index, num_slices, q),
                         daemon=True) for k, q in enumerate(queues)]
    for p in procs:
        p.start()
    try:
        live = list(range(workers))
        while live:
            for k in list(live):
                while True:
                    try:
                        status, payload = queues[k].get(timeout=5.0)
                        break
                    except queue.Empty:
                        if not procs[k].is_alive():
                            raise DataError(f"curation worker {k} died (exit code {procs[k].exitcode})") from None
                if status == "error":
                    raise DataError(f"curation worker {k} failed: {payload}")
                if status == "done":
                    live.remove(k)
                    continue
                yield payload
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join(timeout=5)


def curate(source: Any, out_dir: str | os.PathLike, val_fraction: float = 0.1, max_count: int = DEFAULT_MAX_COUNT,
           max_bytes: int = DEFAULT_MAX_BYTES, shuffle_seed: int | None = 0, shuffle_buffer: int = 4096,
           stages: Sequence[Stage] = (), workers: int = 1, progress: bool = True,
           extra_generator: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write a source's episodes to `{train,val}-%06d.tar` shards in out_dir, then the manifest; return it."""
    from tqdm.auto import tqdm

    if not 0.0 <= val_fraction < 1.0:
        raise InputError(f"val_fraction: expected 0 <= value < 1, got {val_fraction}")
    info = source.describe()
    out = Path(out_dir)
    writers = {s: ShardWriter(out, s, max_count, max_bytes, shuffle_seed if shuffle_seed is None else shuffle_seed + i,
                              shuffle_buffer) for i, s in enumerate(("train", "val"))}
    dropped = 0
    bar = tqdm(total=info.get("num_episodes"), desc=f"curate {info.get('source', 'episodes')}", unit="ep",
               disable=not progress, dynamic_ncols=True)
    with bar:
        for i, sample in enumerate(iter_samples(source, stages, workers)):
            bar.update(1)
            if sample is None:
                dropped += 1
                continue
            writers[split_of(i - dropped, val_fraction)].write(sample)
    splits = {s: w.close() for s, w in writers.items()}
    generator = {"source": info, "val_fraction": val_fraction, "max_count": max_count, "max_bytes": max_bytes,
                 "shuffle_seed": shuffle_seed, "dropped": dropped, **(extra_generator or {})}
    return write_manifest(out, splits, generator)


def summary_table(manifest: dict[str, Any], out_dir: str | os.PathLike) -> Any:
    """A rich Table of episodes, shards and size per split."""
    from rich.table import Table

    table = Table(title=f"curated {out_dir}")
    for col in ("split", "episodes", "shards", "MB"):
        table.add_column(col, justify="right" if col != "split" else "left")
    for split, v in sorted(manifest["splits"].items()):
        mb = sum(s["bytes"] for s in v["shards"]) / 2**20
        table.add_row(split, str(v["num_episodes"]), str(len(v["shards"])), f"{mb:.2f}")
    dropped = manifest.get("generator", {}).get("dropped", 0)
    if dropped:
        table.caption = f"{dropped} episodes dropped by labelling stages"
    return table


def run_curation(cfg: Any) -> dict[str, Any]:
    """Hydra entry: instantiate `cfg.source` (and `cfg.stages`), curate into `cfg.out_dir`, print a summary."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf
    from rich.console import Console

    if cfg.get("out_dir") in (None, "", "???"):
        raise InputError("out_dir: give the folder for the shards, e.g. out_dir=data/synthetic")
    source = instantiate(cfg.source)
    stages = [instantiate(s) for s in (cfg.get("stages") or [])]
    shards = cfg.get("shards") or {}
    manifest = curate(
        source, cfg.out_dir,
        val_fraction=float(cfg.get("val_fraction", 0.1)),
        max_count=int(shards.get("max_count", DEFAULT_MAX_COUNT)),
        max_bytes=int(shards.get("max_bytes", DEFAULT_MAX_BYTES)),
        shuffle_seed=cfg.get("seed", 0), shuffle_buffer=int(shards.get("shuffle_buffer", 4096)),
        stages=stages, workers=int(cfg.get("workers", 1)), progress=bool(cfg.get("progress", True)),
        extra_generator={"config": OmegaConf.to_container(cfg, resolve=True)},
    )
    Console(stderr=True).print(summary_table(manifest, cfg.out_dir))
    return manifest

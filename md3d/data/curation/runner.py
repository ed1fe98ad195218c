"""Curation runner: source -> (labelling stages) -> train/val WebDataset shards + manifest + summary table.

Extending: a new source is a class implementing `md3d.data.curation.sources.EpisodeSource` plus
`conf/source/<name>.yaml` with its `_target_`. Labelling (perception, trackers) plugs in as `stages`:
callables `Episode -> Episode | None` applied in order in whichever process produces the episode (None
drops it, counted as `dropped`); `run_curation` builds them from `cfg.stages` (a list of `_target_`
configs) when present. A source may also bring its own first stages (`source.stages()`, e.g. the Bridge
labeller turning a BridgeEpisode into an Episode); a stage may raise `md3d.data.curation.filters.Rejected`
to drop an episode with a named reason, counted per reason in the manifest and the summary table.

Bridge-scale runs: `dry_run` lists a source's episodes without running any model (`source.preview()`);
`curate_slice` writes slice i of n atomically under `out_dir/slices/` and skips a slice already written with
the same settings (resumable, idempotent: one SLURM array job per slice via Hydra's submitit launcher);
`merge_slices` writes the global manifest over all slices' shards.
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

from md3d.data.curation.filters import STAGES, Rejected
from md3d.data.episodes.schema import Episode
from md3d.data.episodes.shards import (
    DEFAULT_MAX_BYTES,
    DEFAULT_MAX_COUNT,
    ShardWriter,
    episode_to_sample,
    read_manifest,
    write_manifest,
)
from md3d.errors import DataError, InputError
from md3d.utils.atomic import atomic_dir, prepare_out_dir, read_marker, write_marker
from md3d.utils.cli import instantiate_checked

log = logging.getLogger(__name__)

SHARDS_KIND = "shards"  # the out_dir marker kind of a shard set (curate.py, data.generate, batch shards)

Stage = Callable[[Episode], "Episode | None"]


def split_of(index: int, val_fraction: float) -> str:
    """'val' for an evenly spread `val_fraction` of stream positions, else 'train' (exact counts)."""
    return "val" if math.floor((index + 1) * val_fraction) > math.floor(index * val_fraction) else "train"


def _apply(ep: Any, stages: Sequence[Stage]) -> Episode | Rejected | None:
    for stage in stages:
        try:
            ep = stage(ep)
        except Rejected as rej:
            return rej
        if ep is None:
            return None
    return ep


def _encode(result: Episode | Rejected | None) -> dict[str, Any] | Rejected | None:
    """An Episode encoded for the shard writer; drops (None) and rejections pass through."""
    return result if result is None or isinstance(result, Rejected) else episode_to_sample(result)


def source_stages(source: Any) -> list[Stage]:
    """The stages a source's items need before they are Episodes (`source.stages()`), or none."""
    get = getattr(source, "stages", None)
    return list(get()) if callable(get) else []


def _slice_worker(source: Any, stages: Sequence[Stage], k: int, n: int, slice_index: int, num_slices: int,
                  out: Any) -> None:
    """Worker process: produce sub-slice k of n of the slice, encoded, into its own queue."""
    try:
        for ep in source.iter_episodes(slice_index + k * num_slices, num_slices * n):
            out.put(("ok", _encode(_apply(ep, stages))))
        out.put(("done", None))
    except BaseException as exc:  # noqa: BLE001 - forwarded to the parent with its traceback
        out.put(("error", f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"))


def iter_samples(source: Any, stages: Sequence[Stage] = (), workers: int = 1, slice_index: int = 0,
                 num_slices: int = 1) -> Iterator[dict[str, Any] | Rejected | None]:
    """Encoded samples of one slice in the source's order (None/Rejected for dropped ones), from `workers` processes.

    Worker k takes every workers-th episode and the parent reads them round-robin, so the order, and with
    it the shards, is the same for any number of workers.
    """
    if workers <= 1:
        for ep in source.iter_episodes(slice_index, num_slices):
            yield _encode(_apply(ep, stages))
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
           extra_generator: dict[str, Any] | None = None, slice_index: int = 0,
           num_slices: int = 1) -> dict[str, Any]:
    """Write a source's episodes (one slice of it) to `{train,val}-%06d.tar` shards in out_dir, then the manifest."""
    import json

    from tqdm.auto import tqdm

    if not 0.0 <= val_fraction < 1.0:
        raise InputError(f"val_fraction: expected 0 <= value < 1, got {val_fraction}")
    info = source.describe()
    stages = [*source_stages(source), *stages]
    out = Path(out_dir)
    writers = {s: ShardWriter(out, s, max_count, max_bytes, shuffle_seed if shuffle_seed is None else shuffle_seed + i,
                              shuffle_buffer) for i, s in enumerate(("train", "val"))}
    dropped = 0
    rejected: dict[str, int] = {}
    seconds: dict[str, float] = {}
    total = info.get("num_episodes")
    if total is not None and num_slices > 1:
        total = len(range(slice_index, int(total), num_slices))
    bar = tqdm(total=total, desc=f"curate {info.get('source', 'episodes')}", unit="ep",
               disable=not progress, dynamic_ncols=True)
    with bar:
        for i, sample in enumerate(iter_samples(source, stages, workers, slice_index, num_slices)):
            bar.update(1)
            if sample is None or isinstance(sample, Rejected):
                dropped += 1
                if isinstance(sample, Rejected):
                    rejected[sample.reason] = rejected.get(sample.reason, 0) + 1
                    _add_seconds(seconds, sample.seconds)
                continue
            if "meta.json" in sample:
                _add_seconds(seconds, json.loads(sample["meta.json"]).get("label_seconds") or {})
            writers[split_of(i - dropped, val_fraction)].write(sample)
            if rejected:
                bar.set_postfix(kept=i + 1 - dropped, rejected=sum(rejected.values()), refresh=False)
    splits = {s: w.close() for s, w in writers.items()}
    generator = {"source": info, "val_fraction": val_fraction, "max_count": max_count, "max_bytes": max_bytes,
                 "shuffle_seed": shuffle_seed, "dropped": dropped, "rejected": rejected,
                 "seconds": {k: round(v, 4) for k, v in seconds.items()}, **(extra_generator or {})}
    if num_slices > 1:
        generator["slice"] = {"index": slice_index, "num_slices": num_slices}
    return write_manifest(out, splits, generator)


def _add_seconds(total: dict[str, float], more: dict[str, float]) -> None:
    for k, v in more.items():
        total[k] = total.get(k, 0.0) + float(v)


def slice_dir(out_dir: str | os.PathLike, slice_index: int, num_slices: int) -> Path:
    """Where slice i of n is written: `out_dir/slices/<i>-of-<n>/`."""
    return Path(out_dir) / "slices" / f"{slice_index:05d}-of-{num_slices:05d}"


def curate_slice(source: Any, out_dir: str | os.PathLike, slice_index: int, num_slices: int,
                 **kwargs: Any) -> dict[str, Any]:
    """Curate slice i of n into its own folder, atomically; a slice already complete is kept (resumable).

    A slice folder appears only when its shards and manifest are complete (built under a temporary name,
    then renamed), so an interrupted job leaves nothing behind and its rerun redoes exactly that slice.
    Rerunning a finished slice is a no-op when its source settings match, and an error when they differ.
    """
    if not 0 <= slice_index < num_slices:
        raise InputError(f"slice: expected 0 <= slice < num_slices={num_slices}, got {slice_index}")
    if read_marker(out_dir) is None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        write_marker(out_dir, SHARDS_KIND, sliced=True)
    final = slice_dir(out_dir, slice_index, num_slices)
    if (final / "manifest.json").is_file():
        done = read_manifest(final)
        if done.get("generator", {}).get("source") != _json_roundtrip(source.describe()):
            raise DataError(f"{final}: written with other source settings; delete it to redo the slice")
        log.info("%s: slice already complete, skipped", final)
        return done
    with atomic_dir(final, kind=SHARDS_KIND) as tmp:
        manifest = curate(source, tmp, slice_index=slice_index, num_slices=num_slices, **kwargs)
    return manifest


def _json_roundtrip(obj: Any) -> Any:
    import json

    from md3d.data.episodes.shards import _json_default

    return json.loads(json.dumps(obj, default=_json_default))


def merge_slices(out_dir: str | os.PathLike, allow_partial: bool = False) -> dict[str, Any]:
    """Write out_dir/manifest.json over every slice's shards (shard names relative to out_dir)."""
    out = Path(out_dir)
    found = sorted((out / "slices").glob("*-of-*/manifest.json"))
    if not found:
        raise DataError(f"{out}/slices: no complete slice to merge (run curate.py slice=i num_slices=n first)")
    counts = {int(p.parent.name.split("-of-")[1]) for p in found}
    if len(counts) != 1:
        raise DataError(f"{out}/slices: slices of different num_slices {sorted(counts)}; keep one set")
    n = counts.pop()
    have = {int(p.parent.name.split("-of-")[0]) for p in found}
    missing = sorted(set(range(n)) - have)
    if missing and not allow_partial:
        raise DataError(f"{out}: slices {missing} of {n} are not complete yet (merge_partial=true to merge anyway)")
    splits: dict[str, dict[str, Any]] = {}
    generator: dict[str, Any] = {}
    rejected: dict[str, int] = {}
    seconds: dict[str, float] = {}
    dropped, seen = 0, set()
    for path in found:
        m = read_manifest(path.parent)
        rel = path.parent.relative_to(out).as_posix()
        for split, v in m["splits"].items():
            dup = seen.intersection(v["keys"])
            if dup:
                raise DataError(f"{path.parent}: episode keys also in another slice, e.g. {sorted(dup)[0]}")
            seen.update(v["keys"])
            agg = splits.setdefault(split, {"num_episodes": 0, "shards": [], "keys": []})
            agg["num_episodes"] += v["num_episodes"]
            agg["keys"] += v["keys"]
            agg["shards"] += [{**sh, "name": f"{rel}/{sh['name']}"} for sh in v["shards"]]
        g = m.get("generator", {})
        generator = generator or {k: v for k, v in g.items() if k != "slice"}
        dropped += int(g.get("dropped", 0))
        for k, v in g.get("rejected", {}).items():
            rejected[k] = rejected.get(k, 0) + int(v)
        _add_seconds(seconds, g.get("seconds", {}))
    generator.update(dropped=dropped, rejected=rejected, seconds={k: round(v, 4) for k, v in seconds.items()},
                     slices={"num_slices": n, "merged": sorted(have), "missing": missing})
    return write_manifest(out, splits, generator, merge=False)


def dry_run(source: Any, slice_index: int = 0, num_slices: int = 1, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """List what a source holds without running any model: one line per episode, then totals."""
    preview = getattr(source, "preview", None)
    info = source.describe()
    if not callable(preview):
        echo(f"{info.get('source', 'source')}: {info.get('num_episodes', '?')} episodes (no per-episode preview)")
        return {"episodes": info.get("num_episodes")}
    n = steps = grasps = releases = 0
    for row in preview(slice_index, num_slices):
        n += 1
        steps += row["steps"]
        grasps += row["grasp"] is not None
        releases += row["release"] is not None
        g = "-" if row["grasp"] is None else row["grasp"]
        r = "-" if row["release"] is None else row["release"]
        echo(f"{row['id']}\tsteps={row['steps']}\tgrasp={g}\trelease={r}\t{row['instruction']!r}")
    totals = {"episodes": n, "steps": steps, "with_grasp": grasps, "with_release": releases}
    echo(f"total: {n} episodes, {steps} steps, {grasps} with a grasp, {releases} with a release "
         f"({info.get('source')}, slice {slice_index}/{num_slices})")
    return totals


def summary_table(manifest: dict[str, Any], out_dir: str | os.PathLike) -> Any:
    """A rich Table of episodes, shards and size per split."""
    from rich.table import Table

    table = Table(title=f"curated {out_dir}")
    for col in ("split", "episodes", "shards", "MB"):
        table.add_column(col, justify="right" if col != "split" else "left")
    for split, v in sorted(manifest["splits"].items()):
        mb = sum(s["bytes"] for s in v["shards"]) / 2**20
        table.add_row(split, str(v["num_episodes"]), str(len(v["shards"])), f"{mb:.2f}")
    gen = manifest.get("generator", {})
    dropped = gen.get("dropped", 0)
    if dropped:
        table.caption = f"{dropped} episodes dropped by labelling stages"
    return table


def labelling_table(manifest: dict[str, Any]) -> Any:
    """A rich Table of episodes in, kept, rejected by reason and seconds per labelling stage; None if unused."""
    from rich.table import Table

    gen = manifest.get("generator", {})
    rejected, seconds = gen.get("rejected") or {}, gen.get("seconds") or {}
    if not rejected and not seconds:
        return None
    kept = sum(v["num_episodes"] for v in manifest["splits"].values())
    seen = kept + int(gen.get("dropped", 0))
    table = Table(title="labelling")
    table.add_column("", justify="left")
    table.add_column("episodes", justify="right")
    table.add_column("share", justify="right")
    table.add_row("in", str(seen), "100%")
    table.add_row("kept", str(kept), f"{100 * kept / max(seen, 1):.1f}%")
    for reason, n in sorted(rejected.items(), key=lambda kv: -kv[1]):
        table.add_row(f"rejected: {reason}", str(n), f"{100 * n / max(seen, 1):.1f}%")
    for stage, sec in sorted(seconds.items(), key=lambda kv: (STAGES.index(kv[0]) if kv[0] in STAGES else len(STAGES), kv[0])):
        table.add_row(f"time: {stage}", f"{sec:.2f} s", f"{1000 * sec / max(seen, 1):.1f} ms/ep")
    return table


def run_curation(cfg: Any) -> dict[str, Any]:
    """Hydra entry: instantiate `cfg.source` (and `cfg.stages`), curate into `cfg.out_dir`, print a summary."""
    from omegaconf import OmegaConf
    from rich.console import Console

    console = Console(stderr=True)
    num_slices = int(cfg.get("num_slices") or 1)
    slice_index = cfg.get("slice")
    if cfg.get("dry_run"):
        source = instantiate_checked(cfg.source, "source")
        return dry_run(source, int(slice_index or 0), num_slices)
    if cfg.get("out_dir") in (None, "", "???"):
        raise InputError("out_dir: give the folder for the shards, e.g. out_dir=data/synthetic")
    if cfg.get("merge"):
        manifest = merge_slices(cfg.out_dir, allow_partial=bool(cfg.get("merge_partial", False)))
        _print_tables(console, manifest, cfg.out_dir)
        return manifest
    sliced = slice_index is not None
    prepare_out_dir(cfg.out_dir, SHARDS_KIND, overwrite=bool(cfg.get("overwrite", False)), resume=sliced)
    source = instantiate_checked(cfg.source, "source")
    stages = [instantiate_checked(s, "stages") for s in (cfg.get("stages") or [])]
    shards = cfg.get("shards") or {}
    kwargs = dict(
        val_fraction=float(cfg.get("val_fraction", 0.1)),
        max_count=int(shards.get("max_count", DEFAULT_MAX_COUNT)),
        max_bytes=int(shards.get("max_bytes", DEFAULT_MAX_BYTES)),
        shuffle_seed=cfg.get("seed", 0), shuffle_buffer=int(shards.get("shuffle_buffer", 4096)),
        stages=stages, workers=int(cfg.get("workers", 1)), progress=bool(cfg.get("progress", True)),
        extra_generator={"config": OmegaConf.to_container(cfg, resolve=True)},
    )
    if slice_index is not None:
        manifest = curate_slice(source, cfg.out_dir, int(slice_index), num_slices, **kwargs)
        _print_tables(console, manifest, slice_dir(cfg.out_dir, int(slice_index), num_slices))
        return manifest
    with atomic_dir(cfg.out_dir, kind=SHARDS_KIND) as tmp:  # a kill leaves the old set (or nothing) in place
        manifest = curate(source, tmp, **kwargs)
    _print_tables(console, manifest, cfg.out_dir)
    return manifest


def _print_tables(console: Any, manifest: dict[str, Any], out_dir: Any) -> None:
    console.print(summary_table(manifest, out_dir))
    table = labelling_table(manifest)
    if table is not None:
        console.print(table)

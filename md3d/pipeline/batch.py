"""Batch synthesis: many jobs from a jobs.jsonl, resumable, failures recorded, episodes written as shards.

Each line of the jobs file is one JSON object with the single-run keys (md3d.pipeline.jobspec: image, prompt,
the clicks, seed, trajectory, num_frames) and optionally a per-job point-map source: `depth`, `intrinsics`,
`depth_scale` (merged into `scene`, switching to scene=depth when the configured source has no depth) or
`scene` (a conf/scene preset name, or `{"name": ..., its settings}`); `id` names the job folder (letters,
digits, '-', '_'; a bad or repeated id fails that job only). Relative paths are relative to
the jobs file. A job's folder appears only when the job has finished (atomic rename), and its done.json
records a hash of its job line, so a rerun skips exactly the finished jobs whose line is unchanged (an
edited line is redone); temp folders of jobs killed mid-way are removed at the start of the next run. A
failing job is written to failures.jsonl with its reason and the rest go on.

At scale, as curate.py: `slice=i num_slices=n` runs jobs i, i+n, i+2n, ... (one SLURM job per slice with
`-m hydra/launcher=slurm_sample 'slice=range(0,n)' num_slices=n`) and writes that slice's shards to
`out_dir/slices/<i>-of-<n>/`; `merge=true` then writes `out_dir/manifest.json` over all slices
(md3d.data.curation.runner.merge_slices, the curation's own merge).
"""

from __future__ import annotations

import hashlib
import json
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from md3d.errors import InputError, Md3dError
from md3d.pipeline.config import SampleConfig
from md3d.pipeline.folders import DONE_MARKER, is_done
from md3d.pipeline.generator import LazyGenerator
from md3d.pipeline.inputs import inputs_from_config
from md3d.pipeline.jobspec import PATH_KEYS, SCENE_KEYS, JobSpec, check_line, job_folder_name, parse_job
from md3d.pipeline.output_keys import HasOutput
from md3d.pipeline.outputs import BATCH_KIND, default_out_dir
from md3d.pipeline.run import run_job
from md3d.utils.atomic import atomic_dir, clean_stale, read_marker, write_marker, write_text_atomic
from md3d.utils.plain import to_plain

DEPTH_PRESET = "depth"  # the point-map source a job's depth / intrinsics / depth_scale switch to


@dataclass
class BatchSummary:
    """What a batch run did."""

    out_dir: Path
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    cleaned: list[str] = field(default_factory=list)
    num_episodes: int = 0
    timings: dict[str, float] = field(default_factory=dict)


def read_jobs(path: str | Path) -> list[dict[str, Any]]:
    """Parse a jobs.jsonl (blank lines and '#' comments skipped); InputError names a malformed line, and a
    line with an unknown key or code (`_target_`, an interpolation: md3d.pipeline.jobspec) refuses the file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"batch: no such jobs file {p}")
    jobs: list[dict[str, Any]] = []
    for number, line in enumerate(p.read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        try:
            job = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"batch: {p.name} line {number}: not JSON ({exc.msg})") from exc
        check_line(job, f"batch: {p.name} line {number}")
        job["_line"] = number
        jobs.append(job)
    if not jobs:
        raise InputError(f"batch: {p.name} has no jobs")
    return jobs


def job_names(jobs: list[dict[str, Any]]) -> list[tuple[str | None, str | None]]:
    """(folder name, None) per job, or (None, reason) for an id that is not a safe folder name or that
    more than one line uses (each such job fails alone; the others go on)."""
    named: list[tuple[str | None, str | None]] = []
    for index, job in enumerate(jobs):
        try:
            named.append((job_folder_name(job.get("id"), index), None))
        except InputError as exc:
            named.append((None, str(exc)))
    count: dict[str, int] = {}
    for name, _ in named:
        if name is not None:
            count[name] = count.get(name, 0) + 1
    return [(None, f"id: {name!r} is used by more than one job (ids must be unique within the file)")
            if name is not None and count[name] > 1 else (name, why) for name, why in named]


def job_id(job: dict[str, Any], index: int) -> str:
    """The job's folder name (md3d.pipeline.jobspec.job_folder_name); InputError for a bad id."""
    return job_folder_name(job.get("id"), index)


def job_hash(job: dict[str, Any]) -> str:
    """SHA-256 of the job line's content (key order and the line number do not count)."""
    text = json.dumps({k: v for k, v in job.items() if k != "_line"}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def finished_with(folder: Path, digest: str) -> bool:
    """True when `folder` holds a finished job whose done.json records this job hash."""
    if not is_done(folder):
        return False
    try:
        return json.loads((folder / DONE_MARKER).read_text()).get("job_hash") == digest
    except (OSError, ValueError, AttributeError):
        return False


def record_job_hash(folder: Path, digest: str) -> None:
    """Add the job hash to a finished job's done.json (atomically; a kill before it just redoes the job)."""
    path = folder / DONE_MARKER
    done = json.loads(path.read_text())
    done["job_hash"] = digest
    write_text_atomic(path, json.dumps(done, indent=1) + "\n")


def job_config(cfg: SampleConfig, job: dict[str, Any], base_dir: Path, index: int = 0) -> SampleConfig:
    """The typed run config of one job: `cfg` with the job's typed keys (md3d.pipeline.jobspec; paths
    resolved against `base_dir`), built and validated as sample.py's own; a job without a seed gets
    `seed + index`, so the jobs of a batch differ yet repeat exactly. A point-map source named by the job is
    md3d's own preset (conf/scene/) with its settings."""
    from md3d.utils.registry import preset

    spec: JobSpec = parse_job(job, int(job.get("_line", 0)))

    def resolve(value: Any) -> Any:
        return value if value is None or Path(str(value)).is_absolute() else str(base_dir / str(value))

    skip = {"line", "id", "scene", *SCENE_KEYS}
    overrides = {k: to_plain(resolve(v) if k in PATH_KEYS else v) for k, v in vars(spec).items()
                 if k not in skip and v is not None}
    overrides.setdefault("image", None)
    overrides.setdefault("seed", cfg.run.seed + index)
    if overrides["image"] is None:
        raise InputError("image: every batch job needs an image")
    base_scene = dict(cfg.perception.scene)
    choice = spec.scene
    if choice is not None and choice.name is not None:  # another point-map source, md3d's own preset
        base_scene = preset("scene", choice.name)
    scene = dict(choice.params) if choice is not None else {}
    unknown = sorted(set(scene) - {k for k in base_scene if not str(k).startswith("_")})
    if unknown:
        raise InputError(f"scene: unknown keys {unknown} for the configured point-map source")
    scene.update({k: to_plain(getattr(spec, k)) for k in SCENE_KEYS if getattr(spec, k) is not None})
    if "depth" in scene:
        scene["depth"] = resolve(scene["depth"])
        if isinstance(scene.get("intrinsics"), str):
            scene["intrinsics"] = resolve(scene["intrinsics"])
        if "depth" not in base_scene or "Synthetic" in str(base_scene.get("_target_", "")):
            base_scene = preset("scene", DEPTH_PRESET)
    return cfg.replace(**overrides, batch=None, scene={**base_scene, **scene})


def batch_slice(cfg: HasOutput) -> tuple[int, int]:
    """(slice index, number of slices) of a batch run; (0, 1) when not sliced; InputError when out of range."""
    num, index = cfg.batch.num_slices, cfg.batch.slice
    try:
        num, index = int(num), int(0 if index is None else index)
    except (TypeError, ValueError) as exc:
        raise InputError(f"slice / num_slices: expected integers, got {cfg.batch.slice!r} / {num!r}") from exc
    if num < 1 or not 0 <= index < num:
        raise InputError(f"slice: expected 0 <= slice < num_slices={num}, got {index}")
    return index, num


def slice_suffix(index: int, num: int) -> str:
    return "" if num == 1 else f"-{index:05d}-of-{num:05d}"


def run_batch(cfg: SampleConfig, generators: LazyGenerator, settings_yaml: str = "") -> BatchSummary:
    """Run every unfinished job of `cfg.batch` (of its slice, with `slice=i num_slices=n`) into
    `cfg.out_dir/jobs/<id>`, then write the shards (`out_dir/shards`, or `out_dir/slices/<i>-of-<n>`)."""
    from tqdm import tqdm

    from md3d.data.curation.runner import slice_dir
    from md3d.pipeline.timing import StageTimer

    jobs_file = Path(str(cfg.batch.batch))
    jobs = read_jobs(jobs_file)
    slice_index, num_slices = batch_slice(cfg)
    mine = [(i, j) for i, j in enumerate(jobs) if i % num_slices == slice_index]
    out = Path(default_out_dir(cfg))
    suffix = slice_suffix(slice_index, num_slices)
    failures_file, batch_file = out / f"failures{suffix}.jsonl", out / f"batch{suffix}.json"
    summary = BatchSummary(out_dir=out)
    out.mkdir(parents=True, exist_ok=True)
    if read_marker(out) is None:
        write_marker(out, BATCH_KIND, jobs_file=str(jobs_file))
    summary.cleaned = [p.name for p in clean_stale(out / "jobs")]  # temp folders of jobs killed mid-way
    timer = StageTimer()
    failures: list[dict[str, Any]] = []
    label = "md3d batch" if num_slices == 1 else f"md3d batch slice {slice_index}/{num_slices}"
    bar = tqdm(mine, desc=label, unit="job")
    named = job_names(jobs)

    def fail(name: Any, job: dict[str, Any], reason: str) -> None:
        summary.failed[str(name)] = reason
        failures.append({"id": name, "line": job["_line"], "image": job.get("image"), "reason": reason})
        write_text_atomic(failures_file, "".join(json.dumps(f) + "\n" for f in failures))
        bar.write(f"job {name} (line {job['_line']}) failed: {reason}")

    for index, job in bar:
        name, bad_id = named[index]
        if name is None:  # not a safe, unique folder name: this job fails, the others go on
            fail(job.get("id"), job, str(bad_id))
            continue
        folder = out / "jobs" / name
        digest = job_hash(job)
        if finished_with(folder, digest):
            summary.skipped.append(name)
            continue
        bar.set_postfix_str(name)
        try:
            job_cfg = job_config(cfg, job, jobs_file.parent, index)
            run_job(job_cfg, inputs_from_config(job_cfg), generators, folder, job_cfg.to_yaml(), timer)
            record_job_hash(folder, digest)
            summary.ran.append(name)
        except Exception as exc:  # noqa: BLE001 - one bad job must not stop the batch; its reason is kept
            fail(name, job, _one_line(exc))
    if not failures and failures_file.exists():
        failures_file.unlink()
    shards = out / "shards" if num_slices == 1 else slice_dir(out, slice_index, num_slices)
    with timer.stage("shards"):
        names = [str(named[i][0]) for i, _ in mine if named[i][0] is not None]
        digests = {str(named[i][0]): job_hash(j) for i, j in mine if named[i][0] is not None}
        summary.num_episodes = write_batch_shards(out, names, digests, shards)
    summary.timings = dict(timer.seconds)
    write_text_atomic(batch_file, json.dumps({
        "jobs_file": str(jobs_file), "jobs": len(jobs), "slice": [slice_index, num_slices], "ran": summary.ran,
        "skipped": summary.skipped, "failed": summary.failed, "cleaned_stale_temps": summary.cleaned,
        "episodes_in_shards": summary.num_episodes, "shards": str(shards), "timings": summary.timings,
    }, indent=1) + "\n")
    return summary


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, Md3dError):
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    where = traceback.extract_tb(exc.__traceback__)[-1] if exc.__traceback__ else None
    place = f" at {Path(where.filename).name}:{where.lineno}" if where else ""
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}{place}"


def write_batch_shards(out: Path, names: list[str], digests: dict[str, str] | None = None,
                       dest: Path | None = None) -> int:
    """Write every finished job of `names` (in jobs-file order) as episodes into `dest` (default
    `out/shards`; replaced as a whole); with `digests` (id -> job hash) only jobs finished with their
    current job line."""
    from md3d.data.episodes.shards import write_shards
    from md3d.pipeline.episode_io import episode_from_folder

    def current(n: str) -> bool:
        folder = out / "jobs" / n
        return finished_with(folder, digests[n]) if digests is not None else is_done(folder)

    done = [out / "jobs" / n for n in names if current(n)]
    if not done:
        return 0
    from md3d.data.curation.runner import SHARDS_KIND

    with atomic_dir(dest or out / "shards", kind=SHARDS_KIND) as tmp:
        write_shards((episode_from_folder(f) for f in done), tmp, split="train",
                     generator={"tool": "sample.py batch", "jobs": len(names)})
    return len(done)

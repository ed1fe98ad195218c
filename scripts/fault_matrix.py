"""Fault-injection matrix for md3d's data-safety promises: every case runs the real CLIs in subprocesses.

    python scripts/fault_matrix.py              # all cases, a table row per case as it finishes
    python scripts/fault_matrix.py -k train     # the cases whose name contains "train"
    python scripts/fault_matrix.py --list

Each case prints: case, expected, observed, PASS/FAIL; the exit code is 1 if any case fails. Kills are
SIGKILL at a chosen moment (after the first shard, during a checkpoint save: the test-only hook
MD3D_TEST_SLOW_CHECKPOINT_S pauses each save halfway); SIGTERM and Ctrl-C (SIGINT) mid-run, a second process
into the same output, and payloads that would `touch` a marker file if a jobs line, the app, an export or
a shard could run code. tests/safety runs the same cases under pytest.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import pickle
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
SMOKE = {"num_episodes": 6, "seed": 0, "resolution": 32, "num_frames": 9, "val_fraction": 0.34, "max_count": 4}
TRAIN = ["experiment=smoke_svd", "logger=csv", "export=false", "trainer.max_steps=2"]


@dataclass
class Case:
    """One fault: what should happen, and the function that provokes it and reports (observed, ok)."""

    name: str
    expected: str
    run: Callable[[Path, dict], tuple[str, bool]]
    slow: bool = False  # trains a model (tens of seconds); tests/safety runs only some of these


CASES: list[Case] = []


def case(name: str, expected: str, slow: bool = False) -> Callable:
    """Register a case function."""

    def deco(fn: Callable[[Path, dict], tuple[str, bool]]) -> Callable:
        CASES.append(Case(name, expected, fn, slow))
        return fn

    return deco


# ------------------------------------------------------------------------------------------ helpers
def environment(work: Path) -> dict:
    """Subprocess environment: this checkout first on the path, one thread, caches and temp under `work`."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MD3D_CACHE=str(work / "cache"), WANDB_MODE="offline")
    env.pop("HYDRA_FULL_ERROR", None)
    tmp = work / "tmpdir"
    tmp.mkdir(parents=True, exist_ok=True)
    env["TMPDIR"] = str(tmp)
    return env


def cli(args: list[str], env: dict, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run `python ARGS` in the repository."""
    return subprocess.run([PY, *args], cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout)


def last_line(text: str) -> str:
    """The last non-empty line."""
    lines = [x for x in text.strip().splitlines() if x.strip()]
    return lines[-1] if lines else ""


def one_line_error(res: subprocess.CompletedProcess, *needles: str) -> tuple[str, bool]:
    """(observed, ok) for "one `error:` line naming `needles`, exit 2, no traceback"."""
    line = last_line(res.stderr)
    ok = (res.returncode == 2 and line.startswith("error:") and "Traceback" not in res.stderr
          and all(n.lower() in line.lower() for n in needles))
    return f"exit {res.returncode}: {line[:110]}", ok


def kill_when(args: list[str], env: dict, ready: Callable[[], bool], timeout: float = 300) -> tuple[bool, str]:
    """Start `python ARGS`, SIGKILL its process group as soon as `ready()` holds; (killed, stderr tail)."""
    proc = subprocess.Popen([PY, *args], cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    deadline = time.monotonic() + timeout
    killed = False
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if ready():
                os.killpg(proc.pid, signal.SIGKILL)
                killed = True
                break
            time.sleep(0.02)
    finally:
        if proc.poll() is None and not killed:
            os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    return killed, (err or "")[-2000:]


def smoke_shards(work: Path) -> Path:
    """The smoke experiment's synthetic shard set, made once under work/cache (what train.py would make)."""
    out = work / "cache" / "synthetic_smoke_32x9"
    if not (out / "manifest.json").is_file():
        code = ("import sys; from md3d.data.synthetic.world import ensure_synthetic_shards as e; "
                f"e(sys.argv[1], **{SMOKE!r})")
        res = subprocess.run([PY, "-c", code, str(out)], cwd=REPO, env=environment(work), capture_output=True,
                             text=True, timeout=600)
        if res.returncode != 0:
            raise RuntimeError(f"could not make the smoke shards: {res.stderr[-1000:]}")
    return out


def copy_tree(src: Path, dst: Path) -> Path:
    """A plain copy of a folder (the cases damage copies, never the shared set)."""
    shutil.copytree(src, dst)
    return dst


def tree_state(folder: Path) -> dict[str, int]:
    """Relative path -> size of every file under `folder` (to show nothing changed)."""
    return {str(p.relative_to(folder)): p.stat().st_size for p in sorted(folder.rglob("*")) if p.is_file()}


def count_episodes(folder: Path, env: dict, allow_partial: bool = False) -> tuple[int | None, str]:
    """Episodes md3d's reader returns from a shard folder (None and the error line if it refuses)."""
    code = ("import sys; from md3d.data.episodes.shards import read_episodes; "
            "print(sum(1 for _ in read_episodes(sys.argv[1], decode_frames=False, allow_partial=sys.argv[2]=='1')))")
    res = subprocess.run([PY, "-c", code, str(folder), "1" if allow_partial else "0"], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=300)
    if res.returncode == 0:
        return int(res.stdout.strip().splitlines()[-1]), ""
    return None, last_line(res.stderr)


@contextlib.contextmanager
def read_only_dir(work: Path) -> Iterator[Path]:
    """A folder nothing can be written into: chmod 0555 for a normal user; for root (who ignores modes) a
    read-only tmpfs mount, else a path under /sys (EPERM)."""
    path = work / "readonly"
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        path.chmod(0o555)
        try:
            yield path
        finally:
            path.chmod(0o755)
        return
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(path)],
                             capture_output=True).returncode == 0
    try:
        yield path if mounted else Path("/sys/md3d-read-only")
    finally:
        if mounted:
            subprocess.run(["umount", str(path)], capture_output=True)


def losses(run_dir: Path) -> dict[int, float]:
    """step -> train/loss of a run's metrics.csv (a resumed step's later row wins)."""
    with open(run_dir / "csv" / "metrics.csv") as fh:
        return {int(r["step"]): float(r["train/loss"]) for r in csv.DictReader(fh) if r.get("train/loss")}


# ------------------------------------------------------------------------------------------ out_dir policy
@case("sample out_dir=folder with user files", "exit 2, one line; user files untouched")
def _sample_user_folder(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    res = cli(["sample.py", f"out_dir={out}"], env)
    obs, ok = one_line_error(res, "did not write")
    kept = (out / "thesis.tex").read_text() == "years of work" and sorted(os.listdir(out)) == ["thesis.tex"]
    return f"{obs}; files kept={kept}", ok and kept


@case("sample out_dir=regular file", "exit 2, one line; file not moved")
def _sample_out_file(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "notes.txt"
    out.write_text("keep me")
    res = cli(["sample.py", f"out_dir={out}"], env)
    obs, ok = one_line_error(res, "file")
    kept = out.read_text() == "keep me" and not (work / ".notes.txt.old").exists()
    return f"{obs}; file kept={kept}", ok and kept


@case("sample rerun into its own output", "refused without overwrite=true; replaced with it")
def _sample_overwrite(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "run"
    first = cli(["sample.py", f"out_dir={out}"], env)
    again = cli(["sample.py", f"out_dir={out}"], env)
    obs, refused = one_line_error(again, "overwrite=true")
    forced = cli(["sample.py", f"out_dir={out}", "overwrite=true"], env)
    ok = first.returncode == 0 and refused and forced.returncode == 0 and (out / "done.json").is_file()
    leftovers = [p.name for p in work.iterdir() if p.name.startswith(".run.")]
    return f"first exit {first.returncode}; {obs}; overwrite exit {forced.returncode}; temps {leftovers}", \
        ok and not leftovers


@case("perception out_dir=folder with user files", "exit 2, one line; user files untouched")
def _perception_user_folder(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "mine"
    out.mkdir()
    (out / "data.csv").write_text("1,2,3")
    rgbd = REPO / ".." / "shared" / "data" / "rgbd" / "tum"
    image = next(iter(sorted(rgbd.glob("*rgb*.png")) or sorted(rgbd.rglob("*.png"))), rgbd / "rgb.png")
    res = cli(["-m", "md3d.perception", f"image={image}", "object=[10,10]", "target=[20,20]",
               "gripper_xyz=[0,0,1]", f"out_dir={out}"], env)
    obs, ok = one_line_error(res, "did not write")
    kept = sorted(os.listdir(out)) == ["data.csv"]
    return f"{obs}; files kept={kept}", ok and kept


@case("perception out_dir=regular file", "exit 2, one line; file not moved")
def _perception_out_file(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "scene.txt"
    out.write_text("keep me")
    res = cli(["-m", "md3d.perception", "image=x.png", "object=[1,1]", "target=[2,2]", f"out_dir={out}"], env)
    obs, ok = one_line_error(res, "file")
    return f"{obs}; kept={out.read_text() == 'keep me'}", ok and out.read_text() == "keep me"


@case("train data.generate over shards without manifest", "exit 2, one line; shards untouched")
def _generate_over_shards(work: Path, env: dict) -> tuple[str, bool]:
    shards = copy_tree(smoke_shards(work), work / "killed_curation")
    (shards / "manifest.json").unlink()
    before = tree_state(shards)
    res = cli(["train.py", *TRAIN, f"data.train_shards={shards}", f"hydra.run.dir={work / 'run'}"], env)
    obs, ok = one_line_error(res, "manifest")
    same = tree_state(shards) == before
    return f"{obs}; shards unchanged={same}", ok and same


@case("evaluate out_dir=folder with user files", "exit 2, one line; user files untouched")
def _evaluate_user_folder(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "mine"
    out.mkdir()
    (out / "results.md").write_text("mine")
    res = cli(["evaluate.py", f"generated={work}", f"reference={smoke_shards(work)}", f"out_dir={out}"], env)
    obs, ok = one_line_error(res, "did not write")
    return f"{obs}", ok and sorted(os.listdir(out)) == ["results.md"]


# ------------------------------------------------------------------------------------------ read-only
def _read_only_case(args: Callable[[Path, Path], list[str]]) -> Callable[[Path, dict], tuple[str, bool]]:
    def run(work: Path, env: dict) -> tuple[str, bool]:
        with read_only_dir(work) as ro:
            res = cli(args(work, ro / "out"), env)
        return one_line_error(res)

    return run


for _name, _args in {
    "train": lambda w, o: ["train.py", *TRAIN, f"hydra.run.dir={o}"],
    "sample": lambda w, o: ["sample.py", f"out_dir={o}"],
    "curate": lambda w, o: ["curate.py", "num_episodes=2", "source.world.image_size=[32,32]", f"out_dir={o}",
                            f"hydra.run.dir={w / 'hydra'}"],
    "evaluate": lambda w, o: ["evaluate.py", f"generated={w}", f"reference={smoke_shards(w)}", f"out_dir={o}"],
}.items():
    case(f"{_name} read-only out_dir", "exit 2, one line")(_read_only_case(_args))


# ------------------------------------------------------------------------------------------ shard sets
@case("curate killed after the first shard", "no finished-looking shards; reader refuses; rerun cleans temp")
def _curate_killed(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "shards"
    args = ["curate.py", "num_episodes=40", "shards.max_count=2", "source.world.image_size=[32,32]",
            "source.world.num_frames=9", "progress=false", f"out_dir={out}", f"hydra.run.dir={work / 'hydra'}"]

    def first_shard() -> bool:
        return any(p.name.startswith("train-") for d in work.glob(".shards.*.partial") for p in d.iterdir())

    killed, _ = kill_when(args, env, first_shard)
    visible = sorted(p.name for p in out.glob("*.tar")) if out.exists() else []
    partial = work / "leftovers"
    stale = list(work.glob(".shards.*.partial"))
    n, refusal = None, ""
    if stale:  # what the kill left: shards without a manifest (as an old md3d would leave at the final name)
        shutil.copytree(stale[0], partial)
        (partial / ".md3d-output.json").unlink(missing_ok=True)
        n, refusal = count_episodes(partial, env)
    rerun = cli([*args[:1], "num_episodes=4", *args[2:]], env)
    cleaned = not list(work.glob(".shards.*.partial"))
    ok = killed and not visible and n is None and "allow_partial" in refusal and rerun.returncode == 0 and cleaned
    return (f"killed={killed}; shards at final name={visible}; reader on the leftovers: {refusal[:60]}; "
            f"rerun exit {rerun.returncode}, stale temp removed={cleaned}"), ok


@case("curate rerun into a complete set, killed", "old set intact and consistent")
def _curate_rerun_killed(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "shards"
    base = ["curate.py", "shards.max_count=2", "source.world.image_size=[32,32]", "source.world.num_frames=9",
            "progress=false", f"out_dir={out}", f"hydra.run.dir={work / 'hydra'}"]
    first = cli([*base, "num_episodes=8", "seed=0"], env)
    before = tree_state(out)
    n0, _ = count_episodes(out, env)
    refused = cli([*base, "num_episodes=8", "seed=1"], env)

    def first_shard() -> bool:
        return any(p.name.startswith("train-") for d in work.glob(".shards.*.partial") for p in d.iterdir())

    killed, _ = kill_when([*base, "num_episodes=40", "seed=1", "overwrite=true"], env, first_shard)
    n1, err = count_episodes(out, env)
    same = tree_state(out) == before
    ok = first.returncode == 0 and refused.returncode == 2 and killed and same and n1 == n0 == 8
    return (f"first exit {first.returncode}, {n0} episodes; rerun w/o overwrite exit {refused.returncode}; "
            f"killed rerun: old set unchanged={same}, reader {n1} episodes {err}"), ok


@case("train on an empty shard folder", "exit 2, one line")
def _empty_shards(work: Path, env: dict) -> tuple[str, bool]:
    empty = work / "empty"
    empty.mkdir()
    res = cli(["train.py", *TRAIN, f"data.train_shards={empty}", "data.generate=null",
               f"hydra.run.dir={work / 'run'}"], env)
    return one_line_error(res, "shards")


@case("train on shards that are all unreadable", "stops with one line; bounded log; skips reported", slow=True)
def _unreadable(work: Path, env: dict) -> tuple[str, bool]:
    bad = copy_tree(smoke_shards(work), work / "bad")
    noise = random.Random(0)
    for tar in bad.glob("*.tar"):  # same size (the manifest still agrees), unreadable content
        tar.write_bytes(noise.randbytes(tar.stat().st_size))
    res = cli(["train.py", *TRAIN, "trainer.max_steps=50", f"data.train_shards={bad}",
               f"hydra.run.dir={work / 'run'}"], env)
    obs, ok = one_line_error(res, "no readable sample")
    size = len(res.stderr.encode())
    report = work / "run" / "skips.json"
    skipped = json.loads(report.read_text())["skipped"] if report.is_file() else None
    return f"{obs}; stderr {size} bytes; skips.json={skipped}", ok and size < 100_000 and bool(skipped)


# ------------------------------------------------------------------------------------------ checkpoints
def _write_malicious(path: Path) -> Path:
    """A torch-format zip whose pickle would run code (creates PWNED beside it) if unpickled unsafely."""

    class Evil:
        def __reduce__(self):  # noqa: ANN204
            return (exec, (f"open({str(path.parent / 'PWNED')!r}, 'w')",))

    with zipfile.ZipFile(path, "w") as z:
        z.writestr("archive/data.pkl", pickle.dumps({"state_dict": Evil()}, protocol=2))
        z.writestr("archive/version", "3\n")
        z.writestr("archive/byteorder", "little")
    return path


@case("train ckpt_path=text file", "exit 2, one line")
def _ckpt_text(work: Path, env: dict) -> tuple[str, bool]:
    f = work / "notes.ckpt"
    f.write_text("not a checkpoint\n")
    return one_line_error(cli(["train.py", *TRAIN, f"ckpt_path={f}", f"hydra.run.dir={work / 'run'}"], env),
                          "ckpt_path")


@case("train ckpt_path=malicious pickle", "exit 2, one line; code not run")
def _ckpt_malicious(work: Path, env: dict) -> tuple[str, bool]:
    f = _write_malicious(work / "evil.ckpt")
    smoke_shards(work)
    res = cli(["train.py", *TRAIN, f"ckpt_path={f}", f"hydra.run.dir={work / 'run'}"], env)
    obs, ok = one_line_error(res, "ckpt_path")
    ran = (work / "PWNED").exists()
    return f"{obs}; code ran={ran}", ok and not ran


@case("train data.batch_size=0", "exit 2, one line")
def _batch_size_zero(work: Path, env: dict) -> tuple[str, bool]:
    return one_line_error(cli(["train.py", *TRAIN, "data.batch_size=0", f"hydra.run.dir={work / 'run'}"], env),
                          "batch_size")


@case("train experiment=nope", "exit 2, one line")
def _experiment_nope(work: Path, env: dict) -> tuple[str, bool]:
    return one_line_error(cli(["train.py", "experiment=nope", f"hydra.run.dir={work / 'run'}"], env), "nope")


@case("train killed during a checkpoint save (/dev/shm)", "no half-written checkpoint; no temp in TMPDIR; "
      "resume works, stale temp removed", slow=True)
def _ckpt_kill(work: Path, env: dict) -> tuple[str, bool]:
    smoke_shards(work)
    shm = Path("/dev/shm") if Path("/dev/shm").is_dir() else work
    run = Path(tempfile.mkdtemp(prefix="md3d-fault-", dir=shm)) / "run"
    try:
        slow = dict(env, **{"MD3D_TEST_SLOW_CHECKPOINT_S": "4"})
        ckpts = run / "checkpoints"
        args = ["train.py", *TRAIN, "trainer.max_steps=4", "callbacks.checkpoint.every_n_train_steps=2",
                f"hydra.run.dir={run}"]

        def mid_save() -> bool:  # the first checkpoint is complete and a later save is half-way
            return (ckpts / "step0000002.ckpt").is_file() and any(p.name.startswith(".") for p in ckpts.iterdir())

        killed, _ = kill_when(args, slow, mid_save)
        temps = [p.name for p in ckpts.iterdir() if p.name.startswith(".")]
        finals = sorted(p.name for p in ckpts.glob("*.ckpt") if not p.name.startswith("."))
        loadable = all(zipfile.is_zipfile(ckpts / n) for n in finals)
        in_tmpdir = [p.name for p in Path(env["TMPDIR"]).iterdir()  # torch's own compile cache is not ours
                     if not p.name.startswith("torchinductor")]
        res = cli([*args, f"ckpt_path={ckpts / 'step0000002.ckpt'}"], env)
        left = [p.name for p in ckpts.iterdir() if p.name.startswith(".")]
        ok = killed and bool(temps) and loadable and not in_tmpdir and res.returncode == 0 and not left
        return (f"killed={killed}; temps beside={temps}; final ckpts={finals} all complete={loadable}; TMPDIR "
                f"entries={in_tmpdir}; resume exit {res.returncode}; temps after resume={left}"), ok
    finally:
        shutil.rmtree(run.parent, ignore_errors=True)


@case("train resume from a half-written checkpoint", "exit 2, one line")
def _ckpt_truncated(work: Path, env: dict) -> tuple[str, bool]:
    smoke_shards(work)
    run = work / "run"
    first = cli(["train.py", *TRAIN, f"hydra.run.dir={run}"], env)
    ckpt = run / "checkpoints" / "last.ckpt"
    if first.returncode != 0 or not ckpt.is_file():
        return f"setup failed: exit {first.returncode} {last_line(first.stderr)}", False
    half = work / "half.ckpt"
    half.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])
    return one_line_error(cli(["train.py", *TRAIN, "trainer.max_steps=4", f"ckpt_path={half}",
                               f"hydra.run.dir={run}"], env), "ckpt_path")


@case("train resumed mid-epoch into the same run folder", "continues in its run folder; losses equal the "
      "uninterrupted run; CSV rows kept", slow=True)
def _resume_mid_epoch(work: Path, env: dict) -> tuple[str, bool]:
    smoke_shards(work)
    common = [*TRAIN, "data.batch_size=1", "callbacks.checkpoint.every_n_train_steps=2"]  # 4 batches an epoch
    full, part = work / "full", work / "part"
    a = cli(["train.py", *common, "trainer.max_steps=4", f"hydra.run.dir={full}"], env)
    b = cli(["train.py", *common, f"hydra.run.dir={part}"], env)
    rows_before = sorted(losses(part)) if b.returncode == 0 else []
    c = cli(["train.py", *common, "trainer.max_steps=4",  # no hydra.run.dir: it continues in the ckpt's run
             f"ckpt_path={part / 'checkpoints' / 'last.ckpt'}"], env)
    if a.returncode or b.returncode or c.returncode:
        return f"exits {a.returncode}, {b.returncode}, {c.returncode}: {last_line(c.stderr or b.stderr)}", False
    la, lb = losses(full), losses(part)
    same = all(abs(la[s] - lb.get(s, float("nan"))) <= 1e-6 * max(1.0, abs(la[s])) for s in (2, 3))
    kept = rows_before == [0, 1] and {0, 1, 2, 3} <= set(lb)
    here = f"run folder: {part}" in c.stdout
    return (f"steps 2,3: full {[round(la[s], 6) for s in (2, 3)]} resumed {[round(lb[s], 6) for s in (2, 3)]}; "
            f"rows before crash kept={kept}; same run folder={here}"), same and kept and here


@case("sample ckpt= export with a truncated weight file", "exit 2, one line")
def _export_truncated(work: Path, env: dict) -> tuple[str, bool]:
    demo = REPO / "assets" / "demo_svd"
    if not (demo / "md3d.json").is_file():
        return "no committed demo export (assets/demo_svd) to damage", False
    export = copy_tree(demo, work / "export")
    weights = max(export.rglob("*.safetensors"), key=lambda p: p.stat().st_size)
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 3])
    return one_line_error(cli(["sample.py", f"ckpt={export}", f"out_dir={work / 'out'}"], env), "export")


# ------------------------------------------------------------------------------------------ sample inputs
@case("sample trajectory={\"gripper\": \"abc\"}", "exit 2, one line")
def _traj_abc(work: Path, env: dict) -> tuple[str, bool]:
    f = work / "traj.json"
    f.write_text('{"gripper": "abc"}')
    return one_line_error(cli(["sample.py", f"trajectory={f}", f"out_dir={work / 'out'}"], env), "gripper")


@case("sample num_frames=0", "exit 2, one line")
def _frames_zero(work: Path, env: dict) -> tuple[str, bool]:
    return one_line_error(cli(["sample.py", "num_frames=0", f"out_dir={work / 'out'}"], env), "num_frames")


@case("sample num_inference_steps=0", "exit 2, one line")
def _steps_zero(work: Path, env: dict) -> tuple[str, bool]:
    return one_line_error(cli(["sample.py", "num_inference_steps=0", f"out_dir={work / 'out'}"], env),
                          "num_inference_steps")


@case("sample grid.shape=[2048,2048,2048]", "exit 2, one line naming limits.max_grid_cells")
def _grid_huge(work: Path, env: dict) -> tuple[str, bool]:
    return one_line_error(cli(["sample.py", "grid.shape=[2048,2048,2048]", f"out_dir={work / 'out'}"], env),
                          "limits.max_grid_cells")


@case("sample 8000x8000 image", "exit 2, one line naming limits.max_image_pixels")
def _image_huge(work: Path, env: dict) -> tuple[str, bool]:
    from PIL import Image

    img = work / "big.png"
    Image.new("RGB", (8000, 8000)).save(img)
    res = cli(["sample.py", f"image={img}", "prompt=put it there", "object=[10,10]", "target=[20,20]",
               "gripper=[30,30]", "scene=depth", f"scene.depth={img}", "scene.intrinsics=[500,500,4000,4000]",
               f"out_dir={work / 'out'}"], env)
    return one_line_error(res, "limits.max_image_pixels")


# ------------------------------------------------------------------------------------------ evaluate, batch
@case("evaluate a 1-frame generated video", "not scored: marked incomplete (exit 2 when nothing else)")
def _one_frame(work: Path, env: dict) -> tuple[str, bool]:
    code = ("import sys, numpy as np; from md3d.data.episodes.shards import read_episodes; from md3d.io.video import "
            "write_video\nfor i, ep in enumerate(read_episodes(sys.argv[1])):\n"
            "    write_video(f'{sys.argv[2]}/{ep.key}.mp4', ep.frames[:1] if i == 0 else ep.frames, fps=5)")
    gen = work / "gen"
    gen.mkdir()
    shards = smoke_shards(work)
    subprocess.run([PY, "-c", code, str(shards), str(gen)], cwd=REPO, env=env, check=True, timeout=300)
    res = cli(["evaluate.py", f"generated={gen}", f"reference={shards}", f"out_dir={work / 'eval'}",
               "include_reference=false", "progress=false"], env)
    out = work / "eval" / "results.json"
    data = json.loads(out.read_text()) if out.is_file() else {}
    rows = data.get("methods") or data.get("rows") or data.get("results") or []
    row = rows[0] if rows else {}
    ok = res.returncode == 0 and row.get("incomplete") == 1 and row.get("episodes") == 5
    return f"exit {res.returncode}; scored {row.get('episodes')}, incomplete {row.get('incomplete')}", ok


USER_SCENE = """import json, sys, numpy as np
from md3d.data.synthetic.world import demo_scene
from md3d.io import write_image
d, out = demo_scene(), sys.argv[1]
write_image(out + "/image.png", d.rgb)
np.save(out + "/depth.npy", d.depth.astype(np.float32))
K = d.K
print(json.dumps({"image": "image.png", "depth": "depth.npy", "intrinsics": [float(K[0, 0]), float(K[1, 1]),
      float(K[0, 2]), float(K[1, 2])], **{k: [float(x) for x in v] for k, v in d.clicks.items()}}))"""


def write_jobs(work: Path, env: dict, prompt: str) -> Path:
    """jobs.jsonl with one job (id "a": the demo scene saved as a user's image + depth) and `prompt`."""
    jobs = work / "jobs.jsonl"
    cached = work / "job_a.json"
    if not cached.is_file():
        res = subprocess.run([PY, "-c", USER_SCENE, str(work)], cwd=REPO, env=env, capture_output=True, text=True,
                             check=True, timeout=300)
        cached.write_text(res.stdout.strip().splitlines()[-1])
    job = json.loads(cached.read_text())
    jobs.write_text(json.dumps({"id": "a", **job, "prompt": prompt}) + "\n")
    return jobs


@case("batch: edited job line (same id) is redone", "second run redoes job; shards carry the new prompt")
def _batch_edit(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "batch"
    for prompt in ("put the red block on the plate", "lift the red block"):
        jobs = write_jobs(work, env, prompt)
        res = cli(["sample.py", f"batch={jobs}", f"out_dir={out}", "num_inference_steps=1"], env)
        if res.returncode:
            return f"exit {res.returncode}: {last_line(res.stderr)}", False
    summary = json.loads((out / "batch.json").read_text())
    code = ("import sys; from md3d.data.episodes.shards import read_episodes; "
            "print([e.instruction for e in read_episodes(sys.argv[1], decode_frames=False)])")
    got = subprocess.run([PY, "-c", code, str(out / "shards")], cwd=REPO, env=env, capture_output=True,
                         text=True, timeout=300).stdout.strip()
    ok = summary["ran"] == ["a"] and got == "['lift the red block']"
    return f"second run ran={summary['ran']} skipped={summary['skipped']}; shard instructions {got}", ok


@case("batch: job killed mid-way leaves a .partial", "next run removes it")
def _batch_stale(work: Path, env: dict) -> tuple[str, bool]:
    jobs = write_jobs(work, env, "put the block on the plate")
    out = work / "batch"
    args = ["sample.py", f"batch={jobs}", f"out_dir={out}", "num_inference_steps=1"]
    killed, _ = kill_when(args, env, lambda: bool(list((out / "jobs").glob(".a.*.partial")))
                          if (out / "jobs").is_dir() else False)
    stale = [p.name for p in (out / "jobs").glob(".*.partial")] if (out / "jobs").is_dir() else []
    res = cli(args, env)
    left = [p.name for p in (out / "jobs").glob(".*.partial")]
    summary = json.loads((out / "batch.json").read_text()) if (out / "batch.json").is_file() else {}
    ok = killed and bool(stale) and not left and bool(summary.get("cleaned_stale_temps"))
    return f"killed={killed}; stale {stale}; rerun exit {res.returncode}, left {left}", ok


# ------------------------------------------------------------------------------------------ trust boundary
def evil(marker: Path) -> dict:
    """A config that runs `touch marker` if anything instantiates it."""
    return {"_target_": "os.system", "command": f"touch {marker}"}


@case("batch: jobs line scene._target_=os.system", "exit 2, one line; the command never runs")
def _jobs_target(work: Path, env: dict) -> tuple[str, bool]:
    jobs = write_jobs(work, env, "put the block on the plate")
    job = json.loads(jobs.read_text())
    jobs.write_text(json.dumps({**job, "scene": evil(work / "PWNED")}) + "\n")
    res = cli(["sample.py", f"batch={jobs}", f"out_dir={work / 'batch'}"], env)
    obs, ok = one_line_error(res, "_target_")
    ran = (work / "PWNED").exists()
    return f"{obs}; command ran={ran}", ok and not ran


APP_RUN = """import json, sys
from md3d.app.session import AppSession, Choices, demo_choices
from md3d.errors import Md3dError
_, c = demo_choices()
c.extra = sys.argv[2]
try:
    AppSession(sys.argv[1], demo_ckpt="null").run(c, lambda *a: None, lambda *a: None)
    print("ran")
except Md3dError as exc:
    print("page message: error: " + str(exc).splitlines()[0])"""


@case("app more settings: ~scene +scene._target_=os.system", "a message in the page; the command never runs")
def _app_target(work: Path, env: dict) -> tuple[str, bool]:
    marker = work / "PWNED"
    observed, ok = [], True
    for extra in (f"~scene +scene._target_=os.system +scene.command='touch {marker}'",
                  f"segmenter._target_=os.system segmenter.command='touch {marker}'", f"hydra.run.dir={marker}"):
        res = subprocess.run([PY, "-c", APP_RUN, str(work / "runs"), extra], cwd=REPO, env=env, capture_output=True,
                             text=True, timeout=300)
        line = last_line(res.stdout)
        observed.append(line[:60])
        ok = ok and line.startswith("page message: error: more settings")
    ran = marker.exists() or (work / "runs").exists()
    return f"{'; '.join(observed)}; command ran={ran}", ok and not ran


def _damaged_export(work: Path, change: Callable[[dict], None]) -> Path | None:
    demo = REPO / "assets" / "demo_svd"
    if not (demo / "md3d.json").is_file():
        return None
    export = copy_tree(demo, work / "export")
    meta = json.loads((export / "md3d.json").read_text())
    change(meta)
    (export / "md3d.json").write_text(json.dumps(meta))
    return export


@case("sample ckpt= export whose md3d.json holds a _target_", "exit 2, one line; the command never runs")
def _export_target(work: Path, env: dict) -> tuple[str, bool]:
    export = _damaged_export(work, lambda m: m["config"].update(scheduler=evil(work / "PWNED")))
    if export is None:
        return "no committed demo export (assets/demo_svd)", False
    obs, ok = one_line_error(cli(["sample.py", f"ckpt={export}", f"out_dir={work / 'out'}"], env), "_target_")
    return f"{obs}; command ran={(work / 'PWNED').exists()}", ok and not (work / "PWNED").exists()


@case("sample ckpt= export asking for 200000 frames", "exit 2, one line naming limits.max_frames, before any work")
def _export_frames(work: Path, env: dict) -> tuple[str, bool]:
    export = _damaged_export(work, lambda m: m["sampling"].update(num_frames=200000))
    if export is None:
        return "no committed demo export (assets/demo_svd)", False
    res = cli(["sample.py", f"ckpt={export}", f"out_dir={work / 'out'}"], env)
    obs, ok = one_line_error(res, "limits.max_frames")
    return f"{obs}; perceived={'perceive' in res.stderr}", ok and "perceive" not in res.stderr


SHARD_META = """import sys
from md3d.data.episodes.shards import SkipCounter, read_episodes, write_shards
eps = list(read_episodes(sys.argv[1]))[:2]
eps[0].meta["estimators"] = {"scene": {"_target_": "os.system", "command": "touch " + sys.argv[3]}}
write_shards(eps, sys.argv[2])
counter = SkipCounter()
print(len(list(read_episodes(sys.argv[2], counter=counter))), counter.count)"""


@case("shards: meta.json holding a _target_", "that sample is refused (skipped, counted); the command never runs")
def _shard_target(work: Path, env: dict) -> tuple[str, bool]:
    marker = work / "PWNED"
    res = subprocess.run([PY, "-c", SHARD_META, str(smoke_shards(work)), str(work / "evil"), str(marker)], cwd=REPO,
                         env=env, capture_output=True, text=True, timeout=300)
    got = last_line(res.stdout)
    return f"episodes read, skipped: {got}; command ran={marker.exists()}", got == "1 1" and not marker.exists()


# ------------------------------------------------------------------------------------------ data promises
FAST = ["num_inference_steps=1", "num_frames=7"]


@case("sample overwrite=true beside the user's notes.txt and mine/", "exit 2 naming both; nothing deleted")
def _overwrite_user_files(work: Path, env: dict) -> tuple[str, bool]:
    out = work / "run"
    first = cli(["sample.py", *FAST, f"out_dir={out}"], env)
    (out / "notes.txt").write_text("mine")
    (out / "mine").mkdir()
    (out / "mine" / "data.csv").write_text("1,2")
    res = cli(["sample.py", *FAST, f"out_dir={out}", "overwrite=true"], env)
    obs, ok = one_line_error(res, "notes.txt", "mine/")
    kept = (out / "notes.txt").is_file() and (out / "mine" / "data.csv").is_file() and (out / "video.mp4").is_file()
    return f"first exit {first.returncode}; {obs}; kept={kept}", first.returncode == 0 and ok and kept


def _terminal_signals() -> None:
    """In the child: Ctrl-C as in a terminal (a background shell job inherits SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(args: list[str], env: dict) -> subprocess.Popen:
    return subprocess.Popen([PY, *args], cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, preexec_fn=_terminal_signals)


def _wait_for(ready: Callable[[], bool], proc: subprocess.Popen, timeout: float = 300) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if ready():
            return True
        time.sleep(0.02)
    return False


def _signal_when(proc: subprocess.Popen, ready: Callable[[], bool], sig: int,
                 timeout: float = 300) -> tuple[bool, str]:
    """Send `sig` once `ready()` holds (or the wait ran out), then wait for the process: (was it ready, its
    stderr); a process that outlives the signal is killed with its group."""
    try:
        was_ready = _wait_for(ready, proc, timeout)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return was_ready, err


def _second_is_refused(args: list[str], lock: Path, env: dict, first_env: dict | None = None) -> tuple[str, bool]:
    """Start `args` (with `first_env`), and once it holds `lock` run the same command again: refused; the
    first finishes."""
    first = _start(args, first_env or env)
    try:
        held = _wait_for(lock.exists, first)
        obs, ok = one_line_error(cli(args, env), "in use by pid")
        _, err = first.communicate(timeout=600)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
            first.wait()
    gone = not lock.exists()
    return (f"second run {obs}; first exit {first.returncode}; lock removed={gone} {last_line(err)[:60]}",
            held and ok and first.returncode == 0 and gone)


@case("two sample.py runs into one new out_dir at once", "the second is refused (exit 2, one line); the first runs")
def _two_samples(work: Path, env: dict) -> tuple[str, bool]:
    return _second_is_refused(["sample.py", *FAST, f"out_dir={work / 'out'}"], work / ".out.md3d-lock", env)


@case("two batch runs into one folder at once", "the second is refused (exit 2, one line); the first runs")
def _two_batches(work: Path, env: dict) -> tuple[str, bool]:
    jobs = write_jobs(work, env, "put the block on the plate")
    return _second_is_refused(["sample.py", f"batch={jobs}", f"out_dir={work / 'batch'}", *FAST],
                              work / ".batch.md3d-lock", env)


@case("two train.py runs into one run folder at once", "the second is refused (exit 2, one line)", slow=True)
def _two_trainings(work: Path, env: dict) -> tuple[str, bool]:
    smoke_shards(work)
    slow = dict(env, **{"MD3D_TEST_SLOW_CHECKPOINT_S": "20"})  # the first run is still saving when the second starts
    return _second_is_refused(["train.py", *TRAIN, f"hydra.run.dir={work / 'run'}"], work / ".run.md3d-lock", env,
                              slow)


@case("batch: ids \"\", \"a/b\", a repeated id and num_frames=200000", "a failures.jsonl line each; the good "
      "job runs; nothing else touched")
def _batch_bad_ids(work: Path, env: dict) -> tuple[str, bool]:
    jobs = write_jobs(work, env, "put the block on the plate")
    job = json.loads(jobs.read_text())
    lines = [{**job, "id": ""}, {**job, "id": "a/b"}, {**job, "id": "twin"}, {**job, "id": "twin"},
             {**job, "id": "big", "num_frames": 200000}, {**job, "id": "good"}]
    jobs.write_text("".join(json.dumps(x) + "\n" for x in lines))
    out = work / "batch"
    res = cli(["sample.py", f"batch={jobs}", f"out_dir={out}", *FAST[:1]], env)
    failures = [json.loads(x) for x in (out / "failures.jsonl").read_text().splitlines()] \
        if (out / "failures.jsonl").is_file() else []
    failed = [f["line"] for f in failures]
    folders = sorted(p.name for p in (out / "jobs").iterdir()) if (out / "jobs").is_dir() else []
    big = next((f["reason"] for f in failures if f["id"] == "big"), "")
    ok = (res.returncode == 1 and failed == [1, 2, 3, 4, 5] and folders == ["good"] and "limits.max_frames" in big
          and (out / "jobs" / "good" / "done.json").is_file())
    return f"exit {res.returncode}; failed lines {failed}; job folders {folders}; big: {big[:50]}", ok


@case("sample out_dir=symlink to an empty folder", "written through the link; link kept")
def _symlink_out(work: Path, env: dict) -> tuple[str, bool]:
    target, link = work / "target", work / "link"
    target.mkdir()
    link.symlink_to(target, target_is_directory=True)
    res = cli(["sample.py", *FAST, f"out_dir={link}"], env)
    ok = res.returncode == 0 and link.is_symlink() and (target / "done.json").is_file()
    return f"exit {res.returncode} {last_line(res.stderr)[:60]}; link kept={link.is_symlink()}; " \
        f"output in the target={(target / 'done.json').is_file()}", ok


@case("sample SIGTERM mid-run", "one line, exit 143, temp removed")
def _sigterm(work: Path, env: dict) -> tuple[str, bool]:
    proc = _start(["sample.py", *FAST, f"out_dir={work / 'out'}"], env)
    started, err = _signal_when(proc, lambda: bool(list(work.glob(".out.*.partial"))), signal.SIGTERM)
    line = last_line(err)
    left = [p.name for p in work.iterdir() if p.name.startswith(".out.")]
    ok = started and proc.returncode == 143 and line.startswith("error: terminated") and "Traceback" not in err \
        and not left and not (work / "out").exists()
    return f"exit {proc.returncode}: {line[:60]}; left {left}", ok


@case("train Ctrl-C before the first checkpoint", "error line; the run folder reruns; a finished one advises "
      "ckpt_path=", slow=True)
def _train_ctrl_c(work: Path, env: dict) -> tuple[str, bool]:
    smoke_shards(work)
    run = work / "run"
    args = ["train.py", *TRAIN, f"hydra.run.dir={run}"]
    proc = _start(args, dict(env, **{"MD3D_TEST_SLOW_CHECKPOINT_S": "30"}))
    saving, err = _signal_when(proc, lambda: (run / "checkpoints").is_dir() and any(
        p.name.startswith(".") for p in (run / "checkpoints").iterdir()), signal.SIGINT, timeout=400)
    line = last_line(err)
    finals = [p.name for p in (run / "checkpoints").glob("*.ckpt") if not p.name.startswith(".")]
    again = cli(args, env)
    third = cli(args, env)
    obs, refused = one_line_error(third, "ckpt_path=")
    ok = (saving and proc.returncode == 130 and line == "error: interrupted" and not finals
          and again.returncode == 0 and refused and "overwrite" not in last_line(third.stderr))
    return (f"interrupted exit {proc.returncode}: {line[:40]}; checkpoints {finals}; rerun exit {again.returncode}; "
            f"third {obs}"), ok


@case("sample trajectory file with NaN / inf", "exit 2, one line, before perception")
def _traj_nan(work: Path, env: dict) -> tuple[str, bool]:
    rows = []
    for i, bad in enumerate(("nan", "inf")):
        f = work / f"traj{i}.csv"
        f.write_text(f"0,0,0.5\n0.1,{bad},0.5\n0.2,0,0.5\n")
        res = cli(["sample.py", f"trajectory={f}", f"out_dir={work / 'out'}"], env)
        obs, ok = one_line_error(res, "NaN or infinite")
        rows.append((obs, ok and "perceive" not in res.stderr))
    return "; ".join(o for o, _ in rows), all(ok for _, ok in rows)


IMAGES = """import sys, numpy as np
from PIL import Image
from md3d.io import read_image
d = sys.argv[1]
ramp = np.linspace(0, 65535, 64 * 32).reshape(32, 64).astype(np.uint16)
Image.fromarray(ramp).save(d + "/grey16.png")
g = read_image(d + "/grey16.png")
img = np.zeros((20, 40, 3), np.uint8); img[:, :20] = 255
exif = Image.Exif(); exif[0x0112] = 6
Image.fromarray(img).save(d + "/phone.jpg", exif=exif, quality=95)
j = read_image(d + "/phone.jpg")
print(int(g.min()), int(g.max()), int(g[16, 32, 0]), j.shape[0], j.shape[1], int(j[:20].mean() > 200))"""


@case("16-bit greyscale PNG; JPEG with EXIF orientation", "scaled (not all white); turned upright")
def _images(work: Path, env: dict) -> tuple[str, bool]:
    res = subprocess.run([PY, "-c", IMAGES, str(work)], cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    got = last_line(res.stdout).split()
    ok = len(got) == 6 and got[:2] == ["0", "255"] and 100 < int(got[2]) < 155 and got[3:] == ["40", "20", "1"]
    return f"grey16 min/max/mid {got[:3]}; jpeg shape {got[3:5]}, upright={got[5:]}", ok


# ------------------------------------------------------------------------------------------ runner
def run_case(c: Case, root: Path) -> tuple[str, bool]:
    """Run one case in its own folder under `root` (shared caches in root/shared)."""
    work = root / "".join(ch if ch.isalnum() else "_" for ch in c.name)[:60]
    work.mkdir(parents=True, exist_ok=True)
    shared = root / "shared_cache"
    shared.mkdir(exist_ok=True)
    (work / "cache").symlink_to(shared, target_is_directory=True)
    try:
        return c.run(work, environment(work))
    except Exception as exc:  # noqa: BLE001 - a broken case is a failed row, the matrix goes on
        return f"case error: {type(exc).__name__}: {str(exc)[:150]}", False


def main(argv: list[str] | None = None) -> int:
    """Run the selected cases and print the table; exit 1 if any failed."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-k", default="", help="only cases whose name contains this")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--keep", action="store_true", help="keep the work folder")
    args = parser.parse_args(argv)
    chosen = [c for c in CASES if args.k.lower() in c.name.lower()]
    if args.list:
        for c in chosen:
            print(c.name)
        return 0
    root = Path(tempfile.mkdtemp(prefix="md3d-fault-matrix-"))
    print("| case | expected | observed | result |\n|---|---|---|---|", flush=True)
    failed = 0
    try:
        for c in chosen:
            start = time.monotonic()
            observed, ok = run_case(c, root)
            observed = observed.replace(str(root), "$W")  # the work folder, to keep rows short
            failed += not ok
            print(f"| {c.name} | {c.expected} | {observed.replace('|', '/')} ({time.monotonic() - start:.0f} s) | "
                  f"{'PASS' if ok else 'FAIL'} |", flush=True)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
        else:
            print(f"work folder: {root}")
    print(f"\n{len(chosen) - failed}/{len(chosen)} cases pass", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

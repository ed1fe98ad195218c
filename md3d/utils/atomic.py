"""Atomic outputs and the out_dir policy: temp beside the final path, rename, never replace what md3d did not make.

The policy every CLI and writer shares (docs/safety.md, "Data safety and trust"):

- A temporary file or folder is created beside its final path (same filesystem), named after the process that
  owns it (`.NAME.p<pid>h<host>.<random>.tmp.EXT` / `.partial`), and renamed into place when complete.
- An md3d output folder carries a marker (`.md3d-output.json`, with its kind). `atomic_dir` replaces an
  existing folder only when it is empty or an md3d output of the same kind; a regular file or a folder
  with someone else's files is never moved or deleted (`OutputError`).
- A finished output's marker lists its files; replacing it (`overwrite=true`) is refused, naming them,
  when anything else is in it (a user's notes beside the videos), and when the marker lists nothing.
- `prepare_out_dir` is the CLI boundary check (before any work): it also refuses to replace an earlier
  md3d output unless `overwrite=true`, and refuses an unwritable location, each with one line.
- An `out_dir` that is a symbolic link is written through: the output replaces what the link points to.
- Temp files/folders left by a killed process on this host are removed by the next atomic write into the
  same folder (`clean_stale`); ones from other hosts are reported, not touched.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import re
import shutil
import signal
import socket
import tempfile
import threading
import time
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from md3d.errors import OutputError

log = logging.getLogger(__name__)

MARKER = ".md3d-output.json"
# Entries other tools put into a folder before md3d writes (Hydra's run dir: its config copy and job log).
FOREIGN_OK = (".hydra",)
_STALE = re.compile(r"^\.(?P<base>.+)\.p(?P<pid>\d+)h(?P<host>[0-9a-f]{8})\.[^./]+\.(?P<what>tmp|partial|old)")


def _umask() -> int:
    """The process umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _host() -> str:
    """An 8-hex-digit tag of this host (temp names say which machine owns them)."""
    return f"{zlib.crc32(socket.gethostname().encode()):08x}"


def _owner_tag() -> str:
    """The `p<pid>h<host>` part of this process's temp names."""
    return f"p{os.getpid()}h{_host()}"


def _pid_alive(pid: int) -> bool:
    """True when a process with this id runs on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _os_error(exc: OSError, where: Path) -> OutputError:
    """An unwritable location as one line (read-only filesystem, no permission, disk full)."""
    why = {errno.EROFS: "read-only filesystem", errno.EACCES: "permission denied", errno.EPERM: "not permitted",
           errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded"}.get(exc.errno)
    return OutputError(f"{where}: cannot write here ({why or exc.strerror or exc})")


# ------------------------------------------------------------------------------------- markers
def read_marker(folder: str | os.PathLike) -> dict[str, Any] | None:
    """The md3d output marker of `folder` (kind, tool, created), or None when it is not an md3d output."""
    path = Path(folder) / MARKER
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("kind"), str) else None


def write_marker(folder: str | os.PathLike, kind: str, **extra: Any) -> Path:
    """Mark `folder` as an md3d output of `kind` (atomically)."""
    info = {"kind": kind, "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), **extra}
    return write_text_atomic(Path(folder) / MARKER, json.dumps(info, sort_keys=True) + "\n")


def _user_entries(folder: Path, foreign: tuple[str, ...] = FOREIGN_OK) -> list[str]:
    """What is in `folder` besides md3d's marker, stale md3d temps and the tools' own entries (`foreign`)."""
    return sorted(e.name for e in folder.iterdir()
                  if e.name != MARKER and e.name not in foreign and not _STALE.match(e.name))


def listing(folder: Path, foreign: tuple[str, ...] = FOREIGN_OK) -> list[str]:
    """Every file and folder under `folder` (relative, '/'-separated) but the marker, stale temps and
    `foreign` entries: what a finished output's marker records as md3d's own."""
    out: list[str] = []
    for name in _user_entries(folder, foreign):
        out.append(name)
        path = folder / name
        if path.is_dir() and not path.is_symlink():
            out += sorted(str(p.relative_to(folder)).replace(os.sep, "/") for p in path.rglob("*"))
    return out


def resolved(path: str | os.PathLike) -> Path:
    """`path`, or where it points when it is a symbolic link (an output is written through the link)."""
    final = Path(path)
    return Path(os.path.realpath(final)) if final.is_symlink() else final


def _shown(names: list[str]) -> str:
    return ", ".join(names[:3]) + (f", ... ({len(names)} in all)" if len(names) > 3 else "")


def not_written_by_md3d(folder: Path, marker: dict[str, Any], foreign: tuple[str, ...] = FOREIGN_OK) -> str | None:
    """Why replacing the md3d output `folder` would delete something md3d did not write there (None when
    everything in it is in its marker's file list)."""
    files = marker.get("files")
    if not isinstance(files, list):
        return (f"{folder} holds an md3d {marker['kind']} output that records no list of its files (an older "
                "md3d wrote it), so md3d cannot tell its files from yours; move it away or choose another out_dir")
    extra = sorted(set(listing(folder, foreign)) - {str(f) for f in files})
    if not extra:
        return None
    tops = sorted({e.split("/", 1)[0] + ("/" if "/" in e else "") for e in extra})
    return (f"{folder} holds files md3d did not write beside its earlier output ({_shown(tops)}); md3d never "
            "deletes them: move them away or choose another out_dir")


def describe_existing(path: str | os.PathLike, kind: str, foreign: tuple[str, ...] = FOREIGN_OK,
                      replacing: bool = True) -> str | None:
    """Why `atomic_dir(path, kind)` may not replace `path` (None when it may: absent, empty, same kind and
    nothing in it but the files its marker lists). `replacing=False`: a folder that is continued, not
    replaced (a batch, a training run), so files added beside md3d's are no reason to refuse."""
    final = resolved(path)
    if not final.exists():
        return None
    if not final.is_dir():
        return f"{final} is an existing file, not a folder; md3d never moves or deletes it (choose another out_dir)"
    marker = read_marker(final)
    entries = _user_entries(final, foreign)
    if marker is None:
        if not entries:
            return None
        return (f"{final} holds files md3d did not write ({_shown(entries)}); md3d never replaces such a folder "
                "(choose a new or empty out_dir)")
    if marker["kind"] != kind:
        return f"{final} holds an md3d {marker['kind']} output, not a {kind} one (choose another out_dir)"
    return not_written_by_md3d(final, marker, foreign) if replacing else None


def prepare_out_dir(path: str | os.PathLike, kind: str, overwrite: bool = False, resume: bool = False,
                    what: str = "out_dir", foreign: tuple[str, ...] = FOREIGN_OK) -> Path:
    """The CLI boundary check of an output folder, before any work: refuse (OutputError, one line) a file,
    a folder with someone else's files, an md3d output of another kind, an earlier output of this kind
    unless `overwrite` (or `resume`: the folder is continued, e.g. a batch or a run), and an unwritable place.
    `foreign` names entries another tool put there first (Hydra's `.hydra`, its job log)."""
    final = resolved(path)
    reason = describe_existing(final, kind, foreign, replacing=not resume)
    if reason:
        raise OutputError(f"{what}: {reason}")
    if final.is_dir() and read_marker(final) is not None and not (overwrite or resume):
        raise OutputError(f"{what}: {final} holds an earlier md3d {kind} output; pass overwrite=true to replace it")
    check_writable(final.parent if not final.is_dir() else final, what)
    return final


def check_writable(folder: Path, what: str = "out_dir") -> None:
    """Raise OutputError unless a file can be created in `folder` (or its first existing ancestor)."""
    probe_dir = Path(folder)
    while not probe_dir.exists() and probe_dir != probe_dir.parent:
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise OutputError(f"{what}: {probe_dir} is a file, so {folder} cannot be made")
    try:  # a real try (os.access says yes to root on a read-only mount)
        fd, probe = tempfile.mkstemp(prefix=f".md3d-probe.{_owner_tag()}.", suffix=".tmp", dir=probe_dir)
    except OSError as exc:
        raise OutputError(f"{what}: {_os_error(exc, probe_dir)}") from exc
    os.close(fd)
    os.unlink(probe)


# ------------------------------------------------------------------------------------- stale temps
def clean_stale(folder: str | os.PathLike, base: str | None = None) -> list[Path]:
    """Remove md3d temp files/folders in `folder` left by dead processes of this host; return what was removed.

    `base` limits it to the temps of one final name. A stale `.old` (a replaced output whose swap was cut
    short) is renamed back when its final name is missing. Temps of live processes or other hosts stay."""
    root = Path(folder)
    removed: list[Path] = []
    try:
        entries = list(os.scandir(root))
    except OSError:
        return removed
    host = _host()
    for entry in entries:
        m = _STALE.match(entry.name)
        if m is None or (base is not None and m["base"] != base):
            continue
        if m["host"] != host:
            log.warning("%s: temp of another host kept (remove it yourself if that job is gone)", entry.path)
            continue
        if _pid_alive(int(m["pid"])):
            continue
        path = Path(entry.path)
        try:
            if m["what"] == "old" and not (root / m["base"]).exists():
                os.replace(path, root / m["base"])
                log.warning("%s: restored from an interrupted replacement", root / m["base"])
                continue
            if entry.is_dir(follow_symlinks=False):
                if read_marker(path) is None:  # never remove a folder that md3d's marker does not vouch for
                    log.warning("%s: unmarked stale folder kept", path)
                    continue
                shutil.rmtree(path)
            else:
                path.unlink()
        except OSError as exc:
            log.warning("%s: could not remove stale temp (%s)", path, exc)
            continue
        removed.append(path)
    if removed:
        log.warning("removed %d stale temp(s) of killed md3d runs in %s", len(removed), root)
    return removed


# ------------------------------------------------------------------------------------- atomic writes
def _mkdir(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError as exc:
        raise OutputError(f"{folder} is an existing file, so nothing can be written under it") from exc
    except OSError as exc:
        raise _os_error(exc, folder) from exc


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM until the block ends (main thread): creating a temp and entering the `try`
    that removes it, or a two-rename swap, is then one step to them. The interrupt arrives just after, where
    the cleanup runs, never between (where it left a temp behind, or no output at all). A signal mask would
    not do: the kernel hands a process's signal to any thread that does not block it, and Python runs the
    handler in the main thread regardless."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: caught.append(signum)) for s in held}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        for s in dict.fromkeys(caught):
            signal.raise_signal(s)  # the handler the block put back runs now


def _temp_beside(final: Path, stem: str, suffix: str, folder: bool) -> Path:
    """A new temp file (or folder) beside `final`, named `.STEM.<owner>.<random>SUFFIX`, with the usual
    permissions (mkstemp makes 0600, mkdtemp 0700). Call it under `signals_deferred` and keep the result in
    the variable the cleanup reads, so no interrupt falls between the two."""
    prefix = f".{stem}.{_owner_tag()}."
    try:
        if folder:
            tmp = Path(tempfile.mkdtemp(prefix=prefix, suffix=suffix, dir=final.parent))
        else:
            fd, name = tempfile.mkstemp(prefix=prefix, suffix=suffix, dir=final.parent)
            os.close(fd)
            tmp = Path(name)
    except OSError as exc:
        raise _os_error(exc, final.parent) from exc
    os.chmod(tmp, (0o777 if folder else 0o666) & ~_umask())
    return tmp


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is fsynced and renamed to `path`, on error removed.

    The temporary name keeps the file's extension (or `suffix`) so writers that pick a format from the
    extension (imageio, numpy, Open3D) still work. An existing folder at `path` is never replaced.
    """
    final = Path(path)
    if final.is_dir():
        raise OutputError(f"{final} is an existing folder; md3d will not replace it with a file")
    _mkdir(final.parent)
    clean_stale(final.parent, final.stem)
    ext = suffix if suffix is not None else "".join(final.suffixes)
    tmp_path: Path | None = None
    try:
        with signals_deferred():
            tmp_path = _temp_beside(final, final.stem, f".tmp{ext}", folder=False)
        yield tmp_path
        _fsync(tmp_path)
        os.replace(tmp_path, final)
    finally:
        if tmp_path is not None and tmp_path.exists():
            tmp_path.unlink()


def _fsync(path: Path) -> None:
    """Flush a finished temp file to disk before it is renamed (a crash then leaves old or new, not torn)."""
    with contextlib.suppress(OSError), open(path, "rb") as fh:
        os.fsync(fh.fileno())


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, kind: str = "output", **marker: Any) -> Iterator[Path]:
    """Yield a marked temporary folder beside `path`; on success it replaces `path`, on error it is removed.

    `path` may be absent, an empty folder or an md3d output of the same `kind` (swapped out, then deleted);
    anything else raises OutputError before the work starts, and again at the end if it changed meanwhile.
    """
    final = resolved(path)
    reason = describe_existing(final, kind)
    if reason:
        raise OutputError(reason)
    _mkdir(final.parent)
    clean_stale(final.parent, final.name)
    tmp: Path | None = None
    keep_tmp = False
    try:
        with signals_deferred():
            tmp = _temp_beside(final, final.name, ".partial", folder=True)
        write_marker(tmp, kind, **marker)
        yield tmp
        write_marker(tmp, kind, **marker, files=listing(tmp))  # what a later overwrite may delete
        reason = describe_existing(final, kind)
        if reason:
            keep_tmp = True
            raise OutputError(f"{reason}; the finished output is kept in {tmp}")
        with signals_deferred():
            _swap_in(tmp, final)
    finally:
        if tmp is not None and tmp.exists() and not keep_tmp:
            shutil.rmtree(tmp, ignore_errors=True)


def _swap_in(tmp: Path, final: Path) -> None:
    """Rename `tmp` to `final`; an existing (empty or same-kind md3d) `final` is moved aside, then removed."""
    if not final.exists():
        os.replace(tmp, final)
        return
    if read_marker(final) is None:  # empty, or only other tools' entries (Hydra's .hydra): carried over
        for entry in list(final.iterdir()):
            os.replace(entry, tmp / entry.name)
        final.rmdir()
        os.replace(tmp, final)
        return
    backup = Path(tempfile.mkdtemp(prefix=f".{final.name}.{_owner_tag()}.", suffix=".old", dir=final.parent))
    os.rmdir(backup)
    os.replace(final, backup)
    os.replace(tmp, final)
    shutil.rmtree(backup, ignore_errors=True)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically and return the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write `text` (UTF-8) to `path` atomically and return the path."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_npz_atomic(path: str | os.PathLike, **arrays: object) -> Path:
    """Write `arrays` to a compressed `.npz` at `path` atomically and return the path."""
    import numpy as np

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return Path(path)

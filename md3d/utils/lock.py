"""One md3d process per output: an exclusive lock on an output folder for the length of a run.

Two runs into one `out_dir` (a sample output, a batch folder, a training run folder) would otherwise both
pass the boundary check and the later one would replace or interleave with the earlier. The lock is a file
beside the output (`.NAME.md3d-lock`, holding the owner's pid and host) locked with flock(2): the kernel
releases it when its process dies, however it dies, so a killed run never blocks the next one; the file
itself is removed by whoever holds it last.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from md3d.errors import OutputError
from md3d.utils.atomic import check_writable, resolved

LOCK_SUFFIX = ".md3d-lock"


def lock_path(output: str | os.PathLike, tag: str = "") -> Path:
    """The lock file of an output folder (beside it; `tag` separates locks that may be held together,
    e.g. the slices of one batch)."""
    final = resolved(output)
    return final.parent / f".{final.name}{tag}{LOCK_SUFFIX}"


def _holder(fd: int) -> str:
    """Who holds the lock, as its file says (pid, host, since)."""
    try:
        info = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
        return f"pid {info['pid']} on {info['host']} since {info['since']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "another md3d process"


@contextlib.contextmanager
def output_lock(output: str | os.PathLike, what: str = "out_dir", tag: str = "") -> Iterator[Path]:
    """Hold the exclusive lock of `output` for the block; OutputError (one line) when another live
    process holds it. Taken before the boundary check, so the check and the run see the same folder."""
    path = lock_path(output, tag)
    check_writable(path.parent, what)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise OutputError(f"{what}: {resolved(output)} is in use by {holder}; wait for that run to end or "
                              f"choose another {what}") from None
        try:  # the previous holder may have removed the file between our open and our lock: lock the new one
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    info = {"pid": os.getpid(), "host": socket.gethostname(), "since": time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                                                      time.gmtime())}
    os.ftruncate(fd, 0)
    os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
    try:
        yield path
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)

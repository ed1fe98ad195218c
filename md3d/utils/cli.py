"""Command-line plumbing shared by every entry point: one-line errors and non-zero exits."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import functools
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

from md3d.errors import Md3dError

F = TypeVar("F", bound=Callable[..., Any])
T = TypeVar("T")

EXIT_BAD_INPUT = 2
# OSErrors that mean "this place cannot be written" (the user's to fix): one line, exit 2.
UNWRITABLE = {errno.EACCES: "permission denied", errno.EPERM: "not permitted", errno.EROFS: "read-only filesystem",
              errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded"}


EXIT_TERMINATED = 143  # 128 + SIGTERM, what a shell reports for a process ended by SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C so every cleanup (temp folders, locks) runs."""


def _on_sigterm(signum: int, frame: Any) -> None:
    raise Terminated()


@contextlib.contextmanager
def interrupt_on_sigterm() -> Iterator[None]:
    """Within the block SIGTERM (a scheduler's stop, `kill PID`) raises Terminated in the main thread."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def fail(message: str, code: int = EXIT_BAD_INPUT) -> None:
    """Print `error: message` on stderr and exit with `code`."""
    print(f"error: {message}", file=sys.stderr, flush=True)
    raise SystemExit(code)


def reports_errors(fn: F) -> F:
    """Decorate a CLI main so md3d errors, missing files and config errors print one line and exit 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from omegaconf.errors import OmegaConfBaseException

        try:
            return fn(*args, **kwargs)
        except Md3dError as exc:
            fail(md3d_error_line(exc))
        except FileNotFoundError as exc:
            fail(f"file not found: {exc.filename or exc}")
        except OSError as exc:
            if exc.errno not in UNWRITABLE:
                raise
            fail(os_error_line(exc))
        except OmegaConfBaseException as exc:
            fail(f"config: {str(exc).splitlines()[0]}")
        except Terminated:
            fail("terminated (SIGTERM); nothing unfinished was kept", code=EXIT_TERMINATED)
        except KeyboardInterrupt:
            fail("interrupted", code=130)
        return None

    return wrapper  # type: ignore[return-value]


def md3d_error_line(exc: BaseException) -> str:
    """The one-line message of an md3d error; one re-raised from a DataLoader worker carries the worker's
    traceback in its message, of which the last line is the original message."""
    text = str(exc)
    if "Original Traceback" not in text:
        return text
    last = [line for line in text.splitlines() if line.strip()][-1]
    return last.split(": ", 1)[1] if ": " in last else last


def instantiate_checked(node: Any, what: str) -> Any:
    """Hydra instantiate, re-raising an md3d error from the constructor as itself (one-line CLI message)."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    try:
        return instantiate(node)
    except InstantiationException as exc:
        cause = exc.__cause__
        if isinstance(cause, Md3dError):
            raise type(cause)(f"{what}: {cause}") from cause
        raise


def os_error_line(exc: OSError) -> str:
    """An unwritable-location OSError as one line: the path and why."""
    where = exc.filename or ""
    return f"cannot write {where}: {UNWRITABLE.get(exc.errno or 0, exc.strerror)}".replace("write :", "write:")


def one_line_config_error(message: str) -> str:
    """Fold Hydra/OmegaConf's multi-line config error into one line (options listed inline, no search path)."""
    parts: list[str] = []
    options: list[str] = []
    for raw in message.splitlines():
        line = raw.strip()
        if not line or line.startswith(("Config search path", "provider=", "full_key:", "object_type=")):
            continue
        if line.startswith("Set the environment variable HYDRA_FULL_ERROR"):
            continue
        if raw.startswith("\t"):  # Hydra lists the available options of a group one per tab-indented line
            options.append(line)
            continue
        parts.append(line.rstrip(":") if line.startswith("Available options") else line)
    text = " ".join(parts)
    if options:
        text += ": " + ", ".join(options)
    return text


def resume_run_dir(ckpt_path: Any, default: str) -> str:
    """Hydra resolver `md3d_resume_dir`: the run folder R of `ckpt_path=R/checkpoints/X.ckpt` when R is an md3d
    training run (its marker), so a resumed run continues in its own folder; else `default`."""
    from pathlib import Path

    from md3d.utils.atomic import read_marker

    if ckpt_path in (None, "", "last"):
        return default
    ckpt = Path(str(ckpt_path)).expanduser()
    run = ckpt.parent.parent
    marker = read_marker(run) if ckpt.parent.name == "checkpoints" else None
    return str(run) if marker is not None and marker.get("kind") == "train" else default


def register_resolvers() -> None:
    """Register md3d's OmegaConf resolvers (idempotent); entry points call it before Hydra composes."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("md3d_resume_dir"):
        OmegaConf.register_new_resolver("md3d_resume_dir", resume_run_dir)


# Hydra's own command-line flags; anything else spelled --name is a mistyped key=value.
HYDRA_FLAGS = {"--help", "--hydra-help", "--version", "--cfg", "--resolve", "--package", "--run", "--multirun",
               "--shell-completion", "--config-path", "--config-name", "--config-dir", "--info",
               "--experimental-rerun"}


def run_hydra(main: Callable[[], Any]) -> Any:
    """Run a `@hydra.main` function so a config typo (unknown key, missing group option, bad override)
    prints one `error: config: ...` line and exits 2 instead of Hydra's multi-line report."""
    import os

    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    for arg in sys.argv[1:]:
        if arg.startswith("--") and arg.split("=", 1)[0] not in HYDRA_FLAGS:
            fail(f"unknown option {arg!r}: settings are key=value (e.g. {arg.lstrip('-').replace('-', '_')}=...)")
    user_wants_full = "HYDRA_FULL_ERROR" in os.environ
    os.environ.setdefault("HYDRA_FULL_ERROR", "1")  # let composition errors reach us rather than Hydra's printer
    try:
        return main()
    except (HydraException, OmegaConfBaseException) as exc:
        if user_wants_full:
            raise
        message = str(exc)
        if isinstance(exc.__cause__, OmegaConfBaseException):
            message += "\n" + str(exc.__cause__)
        fail(f"config: {one_line_config_error(message)}")
    except OSError as exc:  # e.g. Hydra cannot create its run folder on a read-only filesystem
        if exc.errno not in UNWRITABLE or user_wants_full:
            raise
        fail(os_error_line(exc))
    return None


def parse_overrides(argv: Sequence[str] | None, options: T, prog: str, about: str) -> T:
    """The `key=value` arguments of a `python -m` tool (the syntax of the Hydra entry points) over the
    defaults in `options` (a dataclass instance; each field's `metadata["help"]` says what it is).

    `--help` lists the keys and exits 0; a token that is not `key=value`, an unknown key, a missing
    required value (`???`) or a value of the wrong type is one `error:` line and exit 2.
    """
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    args = list(sys.argv[1:] if argv is None else argv)
    fields = dataclasses.fields(options)  # type: ignore[arg-type]
    if any(a in ("-h", "--help") for a in args):
        print(f"usage: {prog} [key=value ...]\n\n{about}\n")
        for f in fields:
            print(f"  {f.name + '=' + str(getattr(options, f.name)):<28} {f.metadata.get('help', '')}".rstrip())
        raise SystemExit(0)
    names = ", ".join(f.name for f in fields) or "none"
    for arg in args:
        if "=" not in arg or arg.startswith("-"):
            fail(f"{prog}: expected key=value arguments (keys: {names}), got {arg!r}")
        if arg.split("=", 1)[0].split(".")[0] not in {f.name for f in fields}:
            fail(f"{prog}: unknown key {arg.split('=', 1)[0]!r} (keys: {names})")
    try:
        merged = OmegaConf.merge(OmegaConf.structured(options), OmegaConf.from_dotlist(args))
        missing = sorted(OmegaConf.missing_keys(merged))
        if missing:
            fail(f"{prog}: missing {', '.join(k + '=...' for k in missing)}")
        return OmegaConf.to_object(merged)  # type: ignore[return-value]
    except OmegaConfBaseException as exc:
        fail(f"config: {one_line_config_error(str(exc))}")
    raise AssertionError("unreachable")


"""Per-stage wall-clock timing of a sampling run and its printed table."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Mapping


class StageTimer:
    """Accumulates wall-clock seconds per named stage, in first-seen order."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time the enclosed block and add it to stage `name`."""
        start = time.perf_counter()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - start)

    def add(self, name: str, seconds: float) -> None:
        """Add `seconds` to stage `name`."""
        self.seconds[name] = self.seconds.get(name, 0.0) + float(seconds)

    @property
    def total(self) -> float:
        """Sum over the top-level stages (names without a '/')."""
        return sum(v for k, v in self.seconds.items() if "/" not in k)


PIPELINE_ORDER = ("compiling kernels", "loading", "perception", "planning", "editing", "generation", "outputs", "shards")


def ordered(seconds: Mapping[str, float]) -> dict[str, float]:
    """Stages in pipeline order (unknown ones last), each followed by its 'stage/part' rows."""
    tops = sorted((k for k in seconds if "/" not in k),
                  key=lambda k: PIPELINE_ORDER.index(k) if k in PIPELINE_ORDER else len(PIPELINE_ORDER))
    out: dict[str, float] = {}
    for top in tops:
        out[top] = seconds[top]
        out.update({k: v for k, v in seconds.items() if k.startswith(top + "/")})
    return out


def timing_table(seconds: Mapping[str, float], title: str = "md3d sample: time per stage"):
    """A rich Table of stage -> seconds and share of the total; 'a/b' rows are indented sub-stages of 'a'."""
    from rich.table import Table

    seconds = ordered(seconds)
    total = sum(v for k, v in seconds.items() if "/" not in k) or 1e-12
    table = Table(title=title)
    table.add_column("stage")
    table.add_column("seconds", justify="right")
    table.add_column("share", justify="right")
    for name, sec in seconds.items():
        label = "  " + name.split("/", 1)[1] if "/" in name else name
        table.add_row(label, f"{sec:.3f}", f"{100 * sec / total:.1f}%")
    table.add_row("total", f"{total:.3f}", "100.0%", style="bold")
    return table


def print_timings(seconds: Mapping[str, float], title: str = "md3d sample: time per stage") -> None:
    """Print the stage table to stderr, so stdout's last line stays the output folder."""
    from rich.console import Console

    Console(stderr=True).print(timing_table(seconds, title))

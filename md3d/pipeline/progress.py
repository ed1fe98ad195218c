"""Progress of a sampling run: stage events for the app / terminal, and denoising steps from the backbone.

A `Reporter` is called as `report(stage, done, total)`: (0, 1) when a stage starts, (1, 1) when it ends, and
(i, n) after each denoising step of the "generate" stage (the backbones' `progress(steps_done, total)`
callback, forwarded by `step_reporter`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

StepProgress = Callable[[int, int], None]
Reporter = Callable[[str, int, int], None]

STAGES = ("perceive", "plan", "condition", "generate", "write")


def quiet(stage: str, done: int, total: int) -> None:
    """A reporter that reports nothing."""


class TerminalReporter:
    """One stderr line per stage and a tqdm bar (stderr) over the denoising steps."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream or sys.stderr
        self._bar: Any = None
        self._finished = False

    def __call__(self, stage: str, done: int, total: int) -> None:
        """Print a line when a stage starts; drive the denoising bar during "generate"."""
        if done == 0:
            number = STAGES.index(stage) + 1 if stage in STAGES else 0
            print(f"md3d [{number}/{len(STAGES)}] {stage} ...", file=self.stream, flush=True)
            self._finished = False
        elif stage == "generate" and total > 1 and not self._finished:
            self._steps(done, total)

    def _steps(self, done: int, total: int) -> None:
        from tqdm.auto import tqdm

        if self._bar is None:
            self._bar = tqdm(total=total, desc="md3d denoising", unit="step", file=self.stream, leave=True)
        self._bar.update(done - self._bar.n)
        if done >= total:
            self._bar.close()
            self._bar = None
            self._finished = True


def step_reporter(report: Reporter, stage: str = "generate") -> StepProgress:
    """A denoising-step callback (steps_done, total) that forwards to `report` as stage `stage`."""
    return lambda done, total: report(stage, done, total)

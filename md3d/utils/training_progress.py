"""Lightning callbacks for what a training run shows and leaves: a step-budget progress bar, final metrics.

`StepProgressBar` counts optimizer steps against `trainer.max_steps` across epochs (Lightning's own bar
counts batches per epoch, which reads oddly with max_epochs=-1 and on resume); `StepLogLines` prints a line
per logging interval in its place when the bar is off; `FinalMetrics` writes the
last logged metrics to `run_dir/final_metrics.json`, which the sweep summary (md3d.utils.sweep) collects.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from lightning.pytorch.callbacks import Callback, TQDMProgressBar
from lightning.pytorch.utilities import rank_zero_only


class StepProgressBar(TQDMProgressBar):
    """tqdm bar `train: <global step>/<max_steps>` (epoch in the description), the step budget of the run."""

    @staticmethod
    def _budget(trainer: Any) -> int | None:
        steps = getattr(trainer, "max_steps", -1)
        return int(steps) if steps is not None and steps > 0 else None

    def on_train_epoch_start(self, trainer: Any, *args: Any) -> None:
        """Set the bar to the step budget once per fit (kept across epochs), else Lightning's behaviour."""
        budget = self._budget(trainer)
        if budget is None:
            super().on_train_epoch_start(trainer, *args)
            return
        bar = self.train_progress_bar
        if bar.total != budget:
            bar.reset(total=budget)
            bar.n = int(trainer.global_step)  # a resumed run starts where it stopped
            bar.refresh()
        bar.set_description(f"train (epoch {trainer.current_epoch}) steps")

    def on_train_batch_end(self, trainer: Any, pl_module: Any, outputs: Any, batch: Any, batch_idx: int) -> None:
        """Advance to the trainer's optimizer step count."""
        budget = self._budget(trainer)
        if budget is None:
            super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)
            return
        n = int(trainer.global_step)
        bar = self.train_progress_bar
        if bar is not None and self._should_update(n, budget) and not bar.disable:
            bar.n = n
            bar.refresh()
            bar.set_postfix(self.get_metrics(trainer, pl_module))

    def on_train_epoch_end(self, trainer: Any, pl_module: Any) -> None:
        """Keep one bar for the whole budget (only the metrics are refreshed at an epoch end)."""
        if self._budget(trainer) is None:
            super().on_train_epoch_end(trainer, pl_module)
        elif not self.train_progress_bar.disable:
            self.train_progress_bar.set_postfix(self.get_metrics(trainer, pl_module))


class StepLogLines(Callback):
    """Without a progress bar (`trainer.enable_progress_bar=false`, e.g. cluster logs): one line per
    `trainer.log_every_n_steps` optimizer steps, `train: step N/<max_steps> (epoch E) <metrics>`, on rank 0."""

    def __init__(self) -> None:
        self._last = -1

    @rank_zero_only
    def on_train_batch_end(self, trainer: Any, pl_module: Any, outputs: Any, batch: Any, batch_idx: int) -> None:
        """Print the line when the optimizer step count reaches a multiple of log_every_n_steps (or the end)."""
        step = int(trainer.global_step)
        every = max(1, int(getattr(trainer, "log_every_n_steps", 1) or 1))
        budget = StepProgressBar._budget(trainer)
        if step == self._last or not (step % every == 0 or step == budget):
            return
        self._last = step
        metrics = []
        for key, value in sorted(trainer.progress_bar_metrics.items()):
            try:
                metrics.append(f"{key}={float(value):.4g}")
            except (TypeError, ValueError):
                continue
        total = f"/{budget}" if budget else ""
        print(f"train: step {step}{total} (epoch {trainer.current_epoch}) {' '.join(metrics)}".rstrip(), flush=True)


class FinalMetrics(Callback):
    """At the end of training, write the last value of every logged scalar to `dirpath/final_metrics.json`."""

    def __init__(self, dirpath: str) -> None:
        self.dirpath = Path(dirpath)

    def on_train_end(self, trainer: Any, pl_module: Any) -> None:
        """Write the file on the global-zero process."""
        from md3d.utils.atomic import write_text_atomic

        if not trainer.is_global_zero:
            return
        metrics: dict[str, float] = {}
        for key, value in trainer.callback_metrics.items():
            try:
                number = float(value)
            except (TypeError, ValueError):
                continue
            if math.isfinite(number):
                metrics[key] = number
        payload = {"global_step": int(trainer.global_step), "epoch": int(trainer.current_epoch), "metrics": metrics}
        self.dirpath.mkdir(parents=True, exist_ok=True)
        write_text_atomic(self.dirpath / "final_metrics.json", json.dumps(payload, indent=1, sort_keys=True) + "\n")

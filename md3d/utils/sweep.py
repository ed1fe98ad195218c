"""The summary of a Hydra multirun: one row per sweep point (its overrides) with its final metrics.

`SweepSummary` is a Hydra Callback (conf/train.yaml `hydra.callbacks`): when the sweep ends it reads every
job's `final_metrics.json` (md3d.utils.training_progress.FinalMetrics) and `.hydra/overrides.yaml`, writes
`<sweep dir>/summary.csv` and prints the table.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

try:
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover - hydra is a dependency
    Callback = object  # type: ignore[assignment,misc]


def _overrides(job_dir: Path) -> dict[str, str]:
    """The job's command-line overrides (key -> value) from Hydra's .hydra/overrides.yaml."""
    from omegaconf import OmegaConf

    path = job_dir / ".hydra" / "overrides.yaml"
    if not path.is_file():
        return {}
    out = {}
    for item in OmegaConf.to_container(OmegaConf.load(path)) or []:
        key, _, value = str(item).partition("=")
        out[key.lstrip("+~")] = value
    return out


def collect(sweep_dir: str | Path) -> list[dict[str, Any]]:
    """One row per job folder of the sweep: job number, the overrides that vary, global step, final metrics."""
    root = Path(sweep_dir)
    jobs = sorted((p for p in root.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name))
    rows = []
    overrides = {job.name: _overrides(job) for job in jobs}
    varying = sorted({k for o in overrides.values() for k in o
                      if len({o2.get(k) for o2 in overrides.values()}) > 1})
    for job in jobs:
        row: dict[str, Any] = {"job": int(job.name)}
        row.update({k: overrides[job.name].get(k, "") for k in varying})
        metrics_file = job / "final_metrics.json"
        if metrics_file.is_file():
            data = json.loads(metrics_file.read_text())
            row["global_step"] = data.get("global_step")
            row.update(data.get("metrics", {}))
        else:
            row["status"] = "no final_metrics.json (failed or still running)"
        rows.append(row)
    return rows


def write_summary(sweep_dir: str | Path) -> Path | None:
    """Write `<sweep_dir>/summary.csv` and print the table; None when the sweep has no job folders."""
    from rich.console import Console
    from rich.table import Table

    from md3d.utils.atomic import write_text_atomic

    rows = collect(sweep_dir)
    if not rows:
        return None
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns)
    writer.writeheader()
    writer.writerows(rows)
    path = write_text_atomic(Path(sweep_dir) / "summary.csv", buf.getvalue())
    table = Table(title=f"sweep summary: {path}")
    for c in columns:
        table.add_column(c, justify="right" if c not in ("status",) else "left")
    for row in rows:
        table.add_row(*[f"{row[c]:.4g}" if isinstance(row.get(c), float) else str(row.get(c, "")) for c in columns])
    Console(width=200).print(table)
    return Path(path)


class SweepSummary(Callback):
    """Hydra callback: summary.csv + a printed table of final metrics per sweep point when a multirun ends."""

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        """Summarise `hydra.sweep.dir`."""
        sweep_dir = Path(str(config.hydra.sweep.dir))
        if sweep_dir.is_dir():
            write_summary(sweep_dir)

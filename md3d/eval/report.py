"""Evaluation reports: the results table (markdown, CSV, JSON), per-episode rows and per-frame error plots."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from md3d.eval.pipeline import PARTS, MethodResult
from md3d.utils.atomic import atomic_path, write_text_atomic

COLUMNS = ("method", "episodes", "psnr", "ssim", "fvd", "traj_error_robot", "traj_error_object", "missing",
           "incomplete")
HEADERS = {
    "method": "Method", "episodes": "Episodes", "psnr": "PSNR ↑", "ssim": "SSIM ↑", "fvd": "FVD ↓",
    "traj_error_robot": "TrajError robot (px) ↓", "traj_error_object": "TrajError object (px) ↓",
    "missing": "Missing",
    "incomplete": "Incomplete",
}


def _fmt(value: Any, col: str) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.3f}" if col == "ssim" else f"{value:.2f}"
    return str(value)


def markdown_table(rows: Sequence[dict[str, Any]]) -> str:
    """A markdown table with one row per method/config."""
    lines = ["| " + " | ".join(HEADERS[c] for c in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(c), c) for c in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def _csv(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({c: "" if r.get(c) is None else r.get(c) for c in columns})
    return buf.getvalue()


def episode_rows(results: Sequence[MethodResult]) -> list[dict[str, Any]]:
    """One row per (method, episode): its metrics, tracker visibility and notes."""
    rows = []
    for res in results:
        for e in res.episodes:
            row: dict[str, Any] = {"method": res.method, "key": e.key, "psnr": e.psnr, "ssim": e.ssim}
            for part in PARTS:
                row[f"traj_error_{part}"] = e.traj_error.get(part)
                row[f"visible_{part}"] = e.visible.get(part)
            row["notes"] = "; ".join(e.notes)
            rows.append(row)
    return rows


def plot_per_frame(results: Sequence[MethodResult], path: str | Path) -> Path:
    """PNG of the per-frame TrajError (robot, object) and PSNR, mean over episodes, one line per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("traj_error_robot", "TrajError robot (px)"), ("traj_error_object", "TrajError object (px)"),
              ("psnr", "PSNR (dB)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), constrained_layout=True)
    for ax, (metric, label) in zip(axes, panels, strict=True):
        for res in results:
            curves = [e.per_frame[metric] for e in res.episodes if metric in e.per_frame]
            if not curves:
                continue
            t = min(len(c) for c in curves)
            stack = np.stack([c[:t] for c in curves])
            mean = stack.mean(axis=0)
            line = ax.plot(np.arange(t), mean, label=res.method)[0]
            if len(curves) > 1:
                ax.fill_between(np.arange(t), stack.min(axis=0), stack.max(axis=0), alpha=0.15,
                                color=line.get_color())
        ax.set_xlabel("frame")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return Path(path)


def write_report(results: Sequence[MethodResult], out_dir: str | Path, extra: dict[str, Any] | None = None) -> dict:
    """Write results.{md,csv,json}, episodes.csv and per_frame.png to `out_dir`; return the JSON object."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = [r.summary() for r in results]
    notes = [f"{r.method}: {r.fvd_note}" for r in results if r.fvd_note]
    notes += [f"{r.method}: {len(r.missing)} reference episodes have no generated video" for r in results if r.missing]
    notes += [f"{r.method}: {len(r.incomplete)} generated videos not scored (incomplete: "
              f"{'; '.join(f'{k}: {v}' for k, v in sorted(r.incomplete.items())[:3])})" for r in results if r.incomplete]
    md = "# Evaluation\n\n" + markdown_table(rows)
    if notes:
        md += "\n" + "\n".join(f"- {n}" for n in notes) + "\n"
    md += "\n![per-frame errors](per_frame.png)\n"
    write_text_atomic(out / "results.md", md)
    write_text_atomic(out / "results.csv", _csv(rows, COLUMNS))
    ep_rows = episode_rows(results)
    ep_cols = ["method", "key", "psnr", "ssim"] + [f"{m}_{p}" for p in PARTS for m in ("traj_error", "visible")]
    write_text_atomic(out / "episodes.csv", _csv(ep_rows, ep_cols + ["notes"]))
    plot_per_frame(results, out / "per_frame.png")
    payload = {"results": rows, "notes": notes, "episodes": ep_rows, **(extra or {})}
    write_text_atomic(out / "results.json", json.dumps(payload, indent=2, default=float) + "\n")
    return payload

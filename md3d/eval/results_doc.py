"""docs/results.{md,json} from a `scripts/train_demo_models.sh` run: the table, sample frames, the commands.

    python -m md3d.eval.results_doc run_dir=runs/demo out_md=docs/results.md out_json=docs/results.json
"""

from __future__ import annotations

import csv
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from md3d.utils.atomic import write_text_atomic

BACKBONES = ("svd", "cogvideox")
# config name suffix -> (condition the model was trained with, trajectory it was sampled with)
VARIANTS = {
    "edited": ("edited", "reference"),
    "first_frame": ("first_frame", "reference"),
    # Counterfactual: planned to pick another object of the same first frame (compare against the plan).
    "edited_other_object": ("edited", "other_object"),
    "first_frame_other_object": ("first_frame", "other_object"),
    "edited_linear": ("edited", "replan:linear"),
    "condition": ("edited", "reference"),  # diagnostic: the decoded edited latent, no denoising
    "vae": ("edited", "reference"),  # diagnostic: the reference through the VAE (a perfect denoiser)
}
# Levels that do not depend on a model: the first frame repeated (generate mode=static), per trajectory.
LEVELS = {"no_motion": "reference", "no_motion_other_object": "other_object"}
# Extra generate arguments of each variant (and level).
GENERATE_ARGS = {"edited_linear": "trajectory=replan planner=linear", "condition": "mode=condition", "vae": "mode=vae",
                 "edited_other_object": "trajectory=other_object", "first_frame_other_object": "trajectory=other_object",
                 "no_motion": "mode=static", "no_motion_other_object": "mode=static trajectory=other_object"}


def _read_json(path: Path) -> dict[str, Any] | None:
    return json.loads(path.read_text()) if path.is_file() else None


def training_summary(run_dir: Path) -> dict[str, Any]:
    """Steps, wall minutes and first/last logged loss of a train.py run folder (Lightning CSV logger)."""
    metrics = run_dir / "csv" / "metrics.csv"
    out: dict[str, Any] = {}
    if metrics.is_file():
        with open(metrics) as fh:
            rows = [r for r in csv.DictReader(fh) if r.get("train/loss")]
        if rows:
            out["train_steps"] = int(rows[-1]["step"]) + 1
            k = max(1, len(rows) // 10)
            out["train_loss_first"] = float(np.mean([float(r["train/loss"]) for r in rows[:k]]))
            out["train_loss_last"] = float(np.mean([float(r["train/loss"]) for r in rows[-k:]]))
    export = _read_json(run_dir / "export" / "md3d.json")
    if export:
        out["global_step"] = export.get("global_step")
    return out


def commands(run: str, backbone: str, variant: str) -> str:
    """The commands of the recipe that produce one configuration's row."""
    cond, traj = VARIANTS[variant]
    model = f"{run}/{backbone}_{cond}"
    gen = (f"python -m md3d.eval.generate ckpt={model}/export reference={run}/data/test "
           f"out_dir={run}/gen/{backbone}_{variant} {GENERATE_ARGS.get(variant, '')}").rstrip()
    train = [f"python train.py experiment=demo_{backbone} condition={cond} backbone.pretrained={run}/vae_{backbone} "
             f"logger=csv hydra.run.dir={model}"]
    # A model trained in several steps (resumed, fine-tuned) records them, one command a line, in history.txt.
    history = Path(model) / "history.txt"
    if history.is_file():
        train = [ln.strip() for ln in history.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    return " && ".join([
        f"python -m md3d.models.vae_pretrain experiment=demo_{backbone} data_dir={run}/data/train "
        f"out_dir={run}/vae_{backbone}",
        *train,
        gen,
        f"python evaluate.py generated={{{backbone}_{variant}: {run}/gen/{backbone}_{variant}}} "
        f"reference={run}/data/test out_dir={run}/eval",
    ])


def collect(run_dir: str | Path) -> list[dict[str, Any]]:
    """One object per configuration: evaluate.py's metrics (vs reference and vs plan) plus training facts."""
    run = Path(run_dir)
    main = _read_json(run / "eval" / "results.json") or {"results": []}
    vs_plan = _read_json(run / "eval_plan" / "results.json") or {"results": []}
    by_method = {r["method"]: r for r in main["results"]}
    plan_by_method = {r["method"]: r for r in vs_plan["results"]}
    out = []
    floor = by_method.get("reference (tracker floor)")
    if floor:
        out.append({"config": "reference videos (tracker floor)", "backbone": None, "condition": None,
                    "trajectory": "reference", **{k: floor.get(k) for k in
                                                  ("traj_error_robot", "traj_error_object", "psnr", "ssim")},
                    "traj_error_robot_vs_plan": floor.get("traj_error_robot"),
                    "traj_error_object_vs_plan": floor.get("traj_error_object"),
                    "episodes": floor.get("episodes"),
                    "command": f"python evaluate.py generated=... reference={run}/data/test (include_reference=true)"})
    for level, traj in LEVELS.items():
        if level in by_method:
            r, p = by_method[level], plan_by_method.get(level, {})
            out.append({"config": f"first frame repeated ({level.replace('_', ' ')})", "backbone": None,
                        "condition": None, "trajectory": traj, "level": level,
                        **{k: r.get(k) for k in ("traj_error_robot", "traj_error_object", "psnr", "ssim")},
                        "traj_error_robot_vs_plan": p.get("traj_error_robot"),
                        "traj_error_object_vs_plan": p.get("traj_error_object"), "episodes": r.get("episodes"),
                        "command": f"python -m md3d.eval.generate ckpt=... reference={run}/data/test "
                                   f"out_dir={run}/gen/{level} {GENERATE_ARGS[level]}"})
    for b in BACKBONES:
        for variant, (cond, traj) in VARIANTS.items():
            name = f"{b}_{variant}"
            if name not in by_method:
                continue
            r, p = by_method[name], plan_by_method.get(name, {})
            out.append({
                "config": name, "backbone": b, "condition": cond, "trajectory": traj,
                "traj_error_robot": r.get("traj_error_robot"), "traj_error_object": r.get("traj_error_object"),
                "psnr": r.get("psnr"), "ssim": r.get("ssim"), "fvd": r.get("fvd"),
                "traj_error_robot_vs_plan": p.get("traj_error_robot"),
                "traj_error_object_vs_plan": p.get("traj_error_object"),
                "episodes": r.get("episodes"), **training_summary(run / f"{b}_{cond}"),
                "command": commands(str(run), b, variant),
            })
    return out


def sample_frames_png(run_dir: str | Path, path: str | Path, configs: list[str], num_episodes: int = 2) -> Path | None:
    """A PNG grid: for a few held-out episodes, the reference and each configuration's frames, the
    reference gripper track drawn in white (the trail) over every row."""
    from md3d.eval.pipeline import load_generated, load_references, reference_tracks, resize_video
    from md3d.io import write_image
    from md3d.viz.overlay import draw_tracks

    run = Path(run_dir)
    refs = load_references(run / "data" / "test", max_episodes=num_episodes)
    gens = {c: load_generated(run / "gen" / c) for c in configs if (run / "gen" / c).is_dir()}
    if not gens:
        return None
    blocks = []
    for key, ep in refs.items():
        uv = reference_tracks(ep)["robot"]
        rows = [ep.frames] + [resize_video(g[key].frames, ep.frames.shape[1:3])[: ep.num_frames]
                              for g in gens.values() if key in g]
        for r in rows:
            drawn = draw_tracks(r, [uv[: len(r)]], [(255, 255, 255)], radius=1)
            blocks.append(np.concatenate(list(drawn[::2]), axis=1))  # every other frame
        blocks.append(np.full((4, blocks[-1].shape[1], 3), 255, np.uint8))
    return write_image(path, np.concatenate(blocks, axis=0))


def counterfactual_png(run_dir: str | Path, path: str | Path, backbone: str = "svd", num_episodes: int = 3,
                       scale: int = 2) -> Path | None:
    """A PNG: for a few counterfactual scenes, three rows of every other frame: the plan over the first
    frame (gripper white, object yellow), the edited model's video and the first-frame model's video,
    each with the plan drawn over it."""
    from md3d.eval.pipeline import load_generated, load_references, plan_tracks, resize_video
    from md3d.io import write_image
    from md3d.viz.overlay import draw_tracks

    run = Path(run_dir)
    names = [f"{backbone}_edited_other_object", f"{backbone}_first_frame_other_object"]
    gens = [load_generated(run / "gen" / n) for n in names if (run / "gen" / n).is_dir()]
    if len(gens) < 2:
        return None
    refs = load_references(run / "data" / "test")
    keys = [k for k in refs if all(k in g for g in gens)][:num_episodes]
    blocks = []
    for key in keys:
        ep = refs[key]
        plan = plan_tracks(gens[0][key], ep.frames.shape[1:3])
        rows = [np.repeat(ep.frames[:1], ep.num_frames, 0)] + [
            resize_video(g[key].frames, ep.frames.shape[1:3])[: ep.num_frames] for g in gens]
        for r in rows:
            drawn = draw_tracks(r, [plan["robot"][: len(r)], plan["object"][: len(r)]],
                                [(255, 255, 255), (255, 230, 0)], radius=1)
            blocks.append(np.kron(np.concatenate(list(drawn[::2]), axis=1), np.ones((scale, scale, 1), np.uint8)))
        blocks.append(np.full((6, blocks[-1].shape[1], 3), 255, np.uint8))
    return write_image(path, np.concatenate(blocks, axis=0)) if blocks else None


def _fmt(v: Any, digits: int = 2) -> str:
    return "—" if v is None else (f"{v:.{digits}f}" if isinstance(v, float) else str(v))


def goal_ratios(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per backbone, edited / first_frame on the counterfactual rows against the plan (robot, object)."""
    by = {r["config"]: r for r in rows}
    out = {}
    for b in BACKBONES:
        e, f = by.get(f"{b}_edited_other_object"), by.get(f"{b}_first_frame_other_object")
        if not e or not f:
            continue
        out[b] = {part: e[f"traj_error_{part}_vs_plan"] / f[f"traj_error_{part}_vs_plan"]
                  for part in ("robot", "object")
                  if e.get(f"traj_error_{part}_vs_plan") and f.get(f"traj_error_{part}_vs_plan")}
    return out


def markdown(rows: list[dict[str, Any]], notes: str = "") -> str:
    """The results page: the table (against the plan first: what each video was told to do), the goal
    ratios, then how it was made."""
    head = ("| Configuration | Trajectory | robot vs plan (px) ↓ | object vs plan (px) ↓ | robot vs reference (px) | "
            "object vs reference (px) | PSNR ↑ | SSIM ↑ | train steps |\n|---|---|---|---|---|---|---|---|---|\n")
    body = "".join(
        f"| {r['config']}{' †' if r.get('carried_from') else ''} | {r['trajectory']} | "
        f"{_fmt(r.get('traj_error_robot_vs_plan'))} | "
        f"{_fmt(r.get('traj_error_object_vs_plan'))} | {_fmt(r['traj_error_robot'])} | "
        f"{_fmt(r['traj_error_object'])} | {_fmt(r['psnr'])} | {_fmt(r['ssim'], 3)} | "
        f"{_fmt(r.get('train_steps') or r.get('global_step'))} |\n" for r in rows)
    ratios = goal_ratios(rows)
    goal = "".join(f"- {b}: counterfactual rows, edited / first frame against the plan: robot "
                   f"{_fmt(v.get('robot'))} (goal <= 0.5), object {_fmt(v.get('object'))} (goal <= 0.6)\n"
                   for b, v in ratios.items())
    carried = sorted({r["carried_from"] for r in rows if r.get("carried_from")})
    mark = "".join(f"\n† carried over unchanged from {c} (that backbone was not retrained in this run).\n"
                   for c in carried)
    return head + body + mark + ("\n" + goal if goal else "") + ("\n" + notes if notes else "")


def carried_rows(rows: list[dict[str, Any]], previous: str | Path | None) -> list[dict[str, Any]]:
    """The rows of a previous results JSON for backbones this run did not train (marked `carried_from`),
    so a run that retrains one backbone keeps the other's measured rows, labelled as such."""
    if not previous or not Path(previous).is_file():
        return []
    present = {r["backbone"] for r in rows if r.get("backbone")}
    old = json.loads(Path(previous).read_text())
    return [{**r, "carried_from": str(previous)} for r in old if r.get("backbone") and r["backbone"] not in present]


def write(run_dir: str | Path, out_md: str | Path, out_json: str | Path, notes_file: str | Path | None = None,
          carry_from: str | Path | None = None) -> None:
    """Write the results page and JSON (and copy the per-frame plot, render the sample frames); rows of
    backbones not in this run are carried over from `carry_from` (a previous results JSON)."""
    rows = collect(run_dir)
    rows += carried_rows(rows, carry_from)
    docs = Path(out_md).parent
    docs.mkdir(parents=True, exist_ok=True)
    per_frame = Path(run_dir) / "eval" / "per_frame.png"
    if per_frame.is_file():
        shutil.copyfile(per_frame, docs / "results_per_frame.png")
    configs = [r["config"] for r in rows if r["backbone"] and r["config"].endswith(("_edited", "_first_frame"))]
    sample_frames_png(run_dir, docs / "results_frames.png", configs)
    counterfactual_png(run_dir, docs / "results_counterfactual.png")
    diagnosis = Path(run_dir) / "diagnosis" / "diagnosis.png"
    if diagnosis.is_file():
        shutil.copyfile(diagnosis, docs / "results_diagnosis.png")
    notes = Path(notes_file).read_text() if notes_file and Path(notes_file).is_file() else ""
    write_text_atomic(out_md, "# Results: demo models and ablations\n\n" + markdown(rows, notes))
    write_text_atomic(out_json, json.dumps(rows, indent=2) + "\n")


@dataclass
class DocOptions:
    """Options of `python -m md3d.eval.results_doc` (`key=value`)."""

    run_dir: str = field(default="runs/demo", metadata={"help": "a scripts/train_demo_models.sh run folder"})
    out_md: str = field(default="docs/results.md", metadata={"help": "the results page"})
    out_json: str = field(default="docs/results.json", metadata={"help": "the rows and their commands"})
    notes: str | None = field(default=None, metadata={"help": "a markdown file appended below the table"})
    carry_from: str | None = field(default=None, metadata={"help": "an earlier results.json: rows of backbones "
                                                                   "not in this run are carried over"})


def _main(argv: list[str] | None = None) -> None:
    from md3d.utils.cli import parse_overrides, reports_errors

    args = parse_overrides(argv, DocOptions(), "python -m md3d.eval.results_doc", __doc__.splitlines()[0])
    reports_errors(write)(args.run_dir, args.out_md, args.out_json, args.notes, args.carry_from)


if __name__ == "__main__":
    _main()

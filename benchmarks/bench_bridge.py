"""Bridge curation throughput: the RLDS reader against the tfrecord package's own loader, and the labelling
stages (weight-free components) per episode. Prints a table; medians of several runs in one process."""

from __future__ import annotations

import statistics
import time
from pathlib import Path

import numpy as np

RLDS = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "bridge_rlds_debug"
REPEATS = 5


def _median_seconds(fn, repeats: int = REPEATS) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def read_md3d() -> int:
    """All episodes with frames decoded, through md3d's reader."""
    from md3d.data.curation.bridge import read_rlds

    return sum(len(ep.frames) for ep in read_rlds(RLDS))


def read_baseline() -> int:
    """The same with tfrecord's example loader (no feature spec) and PIL decoding of image_0."""
    from tfrecord.reader import tfrecord_loader

    from md3d.data.curation.bridge import decode_image

    n = 0
    for ex in tfrecord_loader(str(next(RLDS.glob("*.tfrecord-*"))), None):
        imgs = ex["steps/observation/image_0"]
        n += len([decode_image(b) for b in imgs])
        np.asarray(ex["steps/observation/state"]).reshape(-1, 7)
    return n


def label_synthetic(num: int = 12) -> tuple[dict[str, float], dict[str, np.ndarray], int]:
    """Weight-free labeller on 96x96 synthetic episodes: median seconds per stage per episode, label errors
    against the exact labels (gripper/object metres over all frames, mask IoU), and the number kept."""
    from md3d.data.curation.labelling.gripper import ColorFingerDetector
    from md3d.data.curation.labelling.grounding import HintBoxGrounder
    from md3d.data.curation.labelling.labeller import BridgeLabeller
    from md3d.data.curation.labelling.pointmaps import DepthPointMaps
    from md3d.data.curation.labelling.synthetic import synthetic_bridge_episode
    from md3d.data.synthetic.world import episode_seed
    from md3d.perception.segmenters import GeometricSegmenter

    lab = BridgeLabeller(DepthPointMaps(intrinsics=None), ColorFingerDetector(), HintBoxGrounder(0.3),
                         GeometricSegmenter(cell_size=1.0))
    per_stage: dict[str, list[float]] = {}
    errors: dict[str, list] = {"gripper": [], "object": [], "mask IoU": []}
    kept = 0
    for i in range(num):
        ep, gt = synthetic_bridge_episode(episode_seed(0, i), {"image_size": 96, "num_frames": 14})
        out = lab(ep)
        if out is None:
            continue
        kept += 1
        for k, v in out.meta["label_seconds"].items():
            per_stage.setdefault(k, []).append(v)
        errors["gripper"].append(np.linalg.norm(out.gripper - gt.gripper, axis=1))
        errors["object"].append(np.linalg.norm(out.object - gt.object, axis=1))
        errors["mask IoU"].append([(out.mask & gt.mask).sum() / max(1, (out.mask | gt.mask).sum())])
    stats = {k: np.concatenate(v) if v else np.zeros(0) for k, v in errors.items()}
    return {k: statistics.median(v) for k, v in per_stage.items()}, stats, kept


def main() -> None:
    """Print the comparison table."""
    if not RLDS.is_dir():
        print(f"skip: {RLDS} not found")
        return
    frames = read_md3d()
    ours, base = _median_seconds(read_md3d), _median_seconds(read_baseline)
    print(f"RLDS debug file: 25 episodes, {frames} frames, median of {REPEATS} runs")
    print(f"{'reader':<34}{'s':>9}{'episodes/s':>12}{'ratio':>8}")
    print(f"{'tfrecord_loader + PIL (baseline)':<34}{base:>9.4f}{25 / base:>12.1f}{1.0:>8.2f}")
    print(f"{'md3d read_rlds (features.json)':<34}{ours:>9.4f}{25 / ours:>12.1f}{base / ours:>8.2f}")
    num = 24
    stages, errors, kept = label_synthetic(num)
    total = sum(stages.values())
    print(f"\nweight-free labelling, 96x96 x 14 frames, {kept} of {num} scenes kept, median seconds per episode")
    for k, v in stages.items():
        print(f"  {k:<12}{v:>9.4f}  ({100 * v / total:4.1f}%)")
    print(f"  {'total':<12}{total:>9.4f}  ({1 / total:.1f} episodes/s)")
    print(f"\nlabels vs exact synthetic labels (all frames of the kept scenes){'':4}{'median':>8}{'p90':>8}{'max/min':>9}")
    for k, v in errors.items():
        last = v.min() if k == "mask IoU" else v.max()
        unit = "" if k == "mask IoU" else " m"
        print(f"  {k + unit:<58}{np.median(v):>8.4f}{np.percentile(v, 90):>8.4f}{last:>9.4f}")

if __name__ == "__main__":
    main()

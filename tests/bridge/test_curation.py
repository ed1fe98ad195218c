"""Bridge curation end to end: synthetic episodes through the weight-free labelling stages match their exact
labels, the shards load in the DataModule; rejections are counted by reason; slices, merge and dry runs."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from md3d.data.curation import filters
from md3d.data.curation.labelling.gripper import ColorFingerDetector
from md3d.data.curation.labelling.grounding import HintBoxGrounder
from md3d.data.curation.labelling.labeller import BridgeLabeller
from md3d.data.curation.labelling.pointmaps import DepthPointMaps
from md3d.data.curation.labelling.source import BridgeSource
from md3d.data.curation.labelling.synthetic import synthetic_bridge_episode
from md3d.data.curation.runner import curate, curate_slice, dry_run, merge_slices
from md3d.data.episodes.shards import read_episodes, read_manifest, write_shards

REPO = Path(__file__).resolve().parents[2]
WORLD = {"image_size": 96, "num_frames": 14}

# Bounds for the weight-free stages on 96x96 synthetic episodes (exact depth, colour finger detector,
# hint box + md3d.perception's geometric segmenter). Measured over 24 scenes (benchmarks/bench_bridge.py):
# gripper error median 9 mm, 90th percentile 13 mm, max 22-42 mm as the synthetic world evolved (the finger
# midpoint is lifted from the fingers' visible faces); object centre median 16-17 mm, max 35-38 mm (the
# visible surface's box misses the hidden half of the object); mask IoU with the exact mask >= 0.78.
GRIPPER_MEDIAN_M, GRIPPER_MAX_M = 0.015, 0.06
OBJECT_MEDIAN_M, OBJECT_MAX_M = 0.035, 0.05
MIN_MASK_IOU = 0.5


def weight_free_labeller() -> BridgeLabeller:
    """The labeller with components that need no weights (synthetic episodes)."""
    from md3d.perception.segmenters import GeometricSegmenter

    return BridgeLabeller(DepthPointMaps(intrinsics=None, name="synthetic"), ColorFingerDetector(),
                          HintBoxGrounder(size=0.3), GeometricSegmenter(cell_size=1.0))


@pytest.fixture(scope="module")
def labelled():
    """Six synthetic scenes as Bridge episodes, their ground truth, and the curated labels."""
    from md3d.data.synthetic.world import episode_seed

    lab = weight_free_labeller()
    out = []
    for i in range(6):
        bep, gt = synthetic_bridge_episode(episode_seed(0, i), WORLD, episode_id=f"s{i}")
        ep = lab(bep)  # None when a quality filter rejects it (counted in lab.stats)
        if ep is not None:
            out.append((bep, gt, ep))
    # All 24 scenes measured pass the filters; allow one rejection so a change in the synthetic world shows
    # up in the bounds below rather than here.
    assert len(out) >= 5, lab.stats.as_dict()
    return out


def test_curated_labels_match_the_synthetic_ground_truth(labelled):
    for bep, gt, ep in labelled:
        assert ep.key == f"bridge_synthetic-s{bep.id[1:]}"
        assert ep.meta["grasp_frame"] == gt.meta["grasp_frame"] and ep.meta["release_frame"] == gt.meta["release_frame"]
        np.testing.assert_array_equal(ep.closed, gt.closed)
        assert ep.meta["object_name"] == gt.meta["object_name"]
        np.testing.assert_allclose(ep.K, gt.K)
        grip = np.linalg.norm(ep.gripper - gt.gripper, axis=1)
        obj = np.linalg.norm(ep.object - gt.object, axis=1)
        assert np.median(grip) < GRIPPER_MEDIAN_M and grip.max() < GRIPPER_MAX_M, (bep.id, grip)
        assert np.median(obj) < OBJECT_MEDIAN_M and obj.max() < OBJECT_MAX_M, (bep.id, obj)
        iou = (ep.mask & gt.mask).sum() / (ep.mask | gt.mask).sum()
        assert iou > MIN_MASK_IOU, (bep.id, iou)
        assert 0.5 < ep.meta["object_radius"] / gt.meta["object_radius"] < 1.2
        # Validation against proprioception: the lifted track fits state[:, :3] up to a similarity.
        assert ep.meta["alignment_rmse"] < 0.015 and ep.meta["alignment_scale"] == pytest.approx(1.0, abs=0.05)
        assert set(ep.meta["label_seconds"]) == {"events", "pointmap", "gripper", "object", "validation"}
        assert ep.meta["estimators"]["gripper"] == "color" and ep.meta["metric"] is True


def test_object_moves_only_while_grasped(labelled):
    for _, gt, ep in labelled:
        g, r = gt.meta["grasp_frame"], gt.meta["release_frame"]
        assert np.ptp(ep.object[: g + 1], axis=0).max() == 0  # static until the grasp
        assert np.ptp(ep.object[r:], axis=0).max() == 0  # static after the release
        offset = ep.object[g:r] - ep.gripper[g:r]
        np.testing.assert_allclose(offset, offset[:1].repeat(len(offset), 0), atol=1e-6)  # carried rigidly


def test_curated_shards_load_in_the_datamodule(labelled, tmp_path):
    from md3d.data.loading.datamodule import EpisodeDataModule

    eps = [ep for _, _, ep in labelled]
    write_shards(eps[:4], tmp_path)
    write_shards(eps[4:], tmp_path, split="val")
    back = {e.key: e for e in read_episodes(tmp_path)}
    assert set(back) == {e.key for e in eps}
    for e in eps:
        np.testing.assert_array_equal(back[e.key].gripper, e.gripper)
        assert back[e.key].meta["alignment_rmse"] == pytest.approx(e.meta["alignment_rmse"])
    dm = EpisodeDataModule(tmp_path, tmp_path, image_size=32, num_frames=4, batch_size=2, num_workers=0)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["frames"].shape == (2, 4, 3, 32, 32) and batch["gripper"].shape == (2, 4, 3)
    assert batch["mask"].shape == (2, 32, 32) and batch["mask"].sum() > 0
    assert all(k.startswith("bridge_synthetic-") for k in batch["key"])


def test_runner_counts_rejections_by_reason(raw_root, tmp_path):
    # Flat test frames: the depth-less trajectories have no geometry, the one with depth shows no gripper.
    from md3d.perception.segmenters import GeometricSegmenter

    lab = BridgeLabeller(DepthPointMaps(), ColorFingerDetector(rgb=(230, 0, 230)), HintBoxGrounder(),
                         GeometricSegmenter())
    source = BridgeSource("raw", str(raw_root), labeller=lab)
    manifest = curate(source, tmp_path / "out", progress=False)
    gen = manifest["generator"]
    assert manifest["counts"] == {"train": 0, "val": 0}
    assert gen["rejected"] == {filters.NO_GEOMETRY: 2, filters.LOST_GRIPPER: 1} and gen["dropped"] == 3
    assert set(gen["seconds"]) >= {"events", "pointmap", "gripper"}


def test_slices_are_resumable_and_merge_into_one_manifest(tmp_path):
    out = tmp_path / "curated"
    kwargs = {"progress": False, "val_fraction": 0.0}

    def source() -> BridgeSource:
        return BridgeSource("synthetic", labeller=weight_free_labeller(), num_episodes=3, world=WORLD)

    first = curate_slice(source(), out, 1, 2, **kwargs)
    kept_1 = first["counts"]["train"]
    assert kept_1 + first["generator"]["dropped"] == 1  # slice 1 of 2 holds episode 1 of 0, 1, 2
    done = out / "slices" / "00001-of-00002" / "manifest.json"
    stamp = done.stat().st_mtime_ns
    assert curate_slice(source(), out, 1, 2, **kwargs) == first  # done: skipped, untouched
    assert done.stat().st_mtime_ns == stamp
    with pytest.raises(Exception, match="not complete"):
        merge_slices(out)
    second = curate_slice(source(), out, 0, 2, **kwargs)
    assert not list((out / "slices").glob(".*"))  # no temporary folders left behind
    merged = merge_slices(out)
    kept = kept_1 + second["counts"]["train"]
    assert merged["counts"] == {"train": kept, "val": 0} and merged["generator"]["slices"]["missing"] == []
    assert merged["generator"]["dropped"] == 3 - kept and kept >= 2
    keys = sorted(e.key for e in read_episodes(out))
    assert keys == sorted(first["splits"]["train"]["keys"] + second["splits"]["train"]["keys"])
    assert all(k.startswith("bridge_synthetic-0_00000") for k in keys)
    names = [sh["name"] for sh in read_manifest(out)["splits"]["train"]["shards"]]
    assert all(n.startswith("slices/0000") for n in names)

def test_dry_run_lists_episodes_without_models(raw_root):
    source = BridgeSource("raw", str(raw_root), labeller={"_target_": "no.such.Model"})  # never built
    lines: list[str] = []
    totals = dry_run(source, echo=lines.append)
    assert totals == {"episodes": 3, "steps": 7 + 8 + 8, "with_grasp": 3, "with_release": 2}
    assert len(lines) == 4 and lines[-1].startswith("total: 3 episodes")
    first = lines[0].split("\t")
    assert first[0] == "toykitchen1_put_spoon_2021-06-01_10-00-00_traj_group0_traj0"
    # Latency-shifted (collected before 2021-07-23): first frame and last action dropped, indices kept.
    assert first[1:4] == ["steps=7", "grasp=3", "release=-"]  # the reopening action was the last one and first[4] == "'put the spoon in the pot'"
    assert lines[1].split("\t")[1:4] == ["steps=8", "grasp=3", "release=6"]


def _curate_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(REPO / "curate.py"), *args, "hydra.run.dir=.", "hydra.output_subdir=null"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_cli_dry_run_on_the_real_rlds_file_and_a_raw_folder(rlds_dir, raw_root):
    res = _curate_cli("source=bridge_rlds", f"source.path={rlds_dir}", "dry_run=true")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert len(lines) == 26 and lines[-1].startswith("total: 25 episodes, 250 steps, 19 with a grasp")
    carrot = next(line for line in lines if line.startswith("berkeley_toysink2_bww_put_carrot_on_plate_val_2\t"))
    assert "steps=10\tgrasp=9\trelease=-\t'put carrot on plate'" in carrot
    res = _curate_cli("source=bridge_raw", f"source.path={raw_root}", "dry_run=true")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1].startswith("total: 3 episodes, 23 steps")
    bad = _curate_cli("source=bridge_raw", "source.path=/no/such/folder", "dry_run=true")
    assert bad.returncode == 2 and "no such folder" in bad.stderr and "Traceback" not in bad.stderr



def test_cli_names_the_missing_checkpoint_before_any_work(rlds_dir, tmp_path):
    res = _curate_cli("source=bridge_rlds", f"source.path={rlds_dir}", f"out_dir={tmp_path / 'out'}", "progress=false")
    assert res.returncode == 2 and "curate.pointmap.checkpoint_dir: missing" in res.stderr, res.stderr
    assert not (tmp_path / "out" / "manifest.json").exists()


def test_manifest_meta_is_json(labelled):
    _, _, ep = labelled[0]
    json.dumps(ep.meta)  # everything in meta.json serialises


def test_label_sheets_show_the_tracks(labelled, tmp_path):
    from md3d.geometry import project
    from md3d.viz.curation import GRIPPER_COLOR, label_sheet, main

    _, _, ep = labelled[0]
    sheet = label_sheet(ep, panels=3, scale=1)
    h, w = ep.frames.shape[1:3]
    assert sheet.shape == (h + 16, 4 * w, 3) and sheet.dtype == np.uint8
    (u, v), _ = project(ep.gripper[-1], ep.K)  # the last panel is the last frame: its gripper marker
    assert tuple(sheet[16 + int(round(v)), 3 * w + int(round(u))]) == GRIPPER_COLOR
    write_shards([e for _, _, e in labelled[:2]], tmp_path / "shards")
    main([f"shards={tmp_path / 'shards'}", "count=1"])
    assert len(list((tmp_path / "shards" / "preview").glob("*.png"))) == 1


def test_real_rlds_episodes_flow_through_the_runner(rlds_dir, tmp_path):
    # Without weights here: 6 clips never close the gripper; the other 19 have no depth for pointmap=depth.
    source = BridgeSource("rlds", str(rlds_dir), labeller=weight_free_labeller())
    manifest = curate(source, tmp_path / "out", progress=False)
    assert manifest["generator"]["rejected"] == {filters.NO_GRASP: 6, filters.NO_GEOMETRY: 19}
    assert manifest["generator"]["source"]["source"] == "bridge_rlds"

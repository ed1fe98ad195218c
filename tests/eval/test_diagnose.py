"""The object-following diagnosis: each measurement on known inputs, and the CLI end to end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from md3d.eval import diagnose, generate

from .disc_world import make_episode

ROOT = Path(__file__).resolve().parents[2]


def test_reference_video_scores_its_own_tracks_and_a_frozen_video_leaves_a_ghost():
    ep = make_episode("disc-0", num_frames=6, seed=1)
    tracks = generate.episode_tracks(ep, "reference")
    own = diagnose.video_stats(ep.frames, ep, tracks)
    assert own.object_visible > 0.5 and own.object < 3.0
    frozen = diagnose.video_stats(np.repeat(ep.frames[:1], ep.num_frames, 0), ep, tracks)
    assert frozen.object > own.object
    plan_uv = diagnose.project_object(ep, tracks)
    if np.linalg.norm(plan_uv - plan_uv[0], axis=1).max() > 6:
        assert frozen.ghost == 1.0  # the object never left its start in a frozen video


def test_cell_stats_count_painted_cells(tiny_svd):
    ep = make_episode("disc-0", num_frames=5, seed=2)
    stats = diagnose.cell_stats(tiny_svd, ep, generate.episode_tracks(ep, "reference"))
    assert stats.object_cells >= 1 and stats.gripper_cells >= 0
    assert 0.0 <= stats.carried_hidden <= 1.0 and 0.0 < stats.object_share < 1.0


def test_region_losses_split_the_same_draws(tiny_svd):
    ep = make_episode("disc-0", num_frames=5, seed=3)
    out = diagnose.region_losses(tiny_svd, ep, draws=2)
    assert out["parts"] > 0 and out["rest"] > 0 and 0 < out["share"] < 1


@pytest.mark.slow
def test_diagnosis_has_every_measurement_and_the_figure_is_drawn(tiny_svd, tmp_path):
    eps = [make_episode(f"disc-{i}", num_frames=5, seed=i) for i in range(2)]
    refs = {e.key: e for e in eps}
    result = diagnose.diagnose(tiny_svd, refs, trajectories=("reference",))
    mean = result["trajectories"]["reference"]["mean"]
    for key in ("object_cells", "condition_keep_object", "condition_erase_object", "condition_keep_ghost"):
        assert key in mean
    assert set(result["vae_roundtrip"]) == {"robot", "object", "object_visible", "ghost", "colour_match",
                                            "colour_match_reference"}
    assert result["vae_roundtrip"]["colour_match_reference"] > 0.9
    assert tiny_svd.config.object_latent.source == "keep"  # restored after the erase measurement
    png = diagnose.diagnostic_figure(tiny_svd, refs, tmp_path / "fig.png", list(refs), trajectory="reference")
    assert png.stat().st_size > 1000
    json.dumps(result)


def test_vae_levels_at_twice_the_resolution_and_restored(tiny_svd):
    eps = [make_episode(f"disc-{i}", num_frames=5, seed=i) for i in range(2)]
    refs = {e.key: e for e in eps}
    size = (tiny_svd.config.height, tiny_svd.config.width)
    with diagnose.at_resolution(tiny_svd, (2 * size[0], 2 * size[1])) as module:
        result = diagnose.diagnose(module, refs, vae_only=True)
        assert generate.vae_roundtrip(module, eps[0]).shape[1:3] == (2 * size[0], 2 * size[1])
    assert (tiny_svd.config.height, tiny_svd.config.width) == size
    assert result["resolution"] == [2 * size[0], 2 * size[1]] and set(result) == {"resolution", "reference", "vae_roundtrip",
                                                                             "no_motion"}
    still = result["no_motion"]
    assert still["colour_match"] == still["colour_match_reference"] > 0.9  # the first frame repeated keeps it
    assert result["reference"]["object"] < still["object"]  # the moving reference beats the frozen video


def test_cli_takes_the_size_and_vae_only_keys():
    """`size=[H,W] vae_only=true` reach `run` (the documented 128x128 measurement)."""
    from md3d.utils.cli import parse_overrides

    args = parse_overrides(["ckpt=E", "reference=R", "out_dir=O", "size=[128,128]", "vae_only=true"],
                           diagnose.DiagnoseOptions(), "python -m md3d.eval.diagnose", "")
    assert list(args.size) == [128, 128] and args.vae_only is True

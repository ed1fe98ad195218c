"""Bridge readers: the real RLDS debug file, generated raw-layout and numpy-format folders."""

from __future__ import annotations

import numpy as np
import pytest

from md3d.data.curation.bridge import collection_date, load_feature_spec, read_numpy, read_raw, read_rlds
from md3d.data.curation.labelling.events import grasp_release
from md3d.errors import DataError

from .conftest import GRASP, N_FRAMES, RELEASE


def test_real_rlds_debug_file_reads_to_25_episodes(rlds_dir):
    eps = list(read_rlds(rlds_dir))
    assert len(eps) == 25
    assert len({e.id for e in eps}) == 25
    instructions = {e.instruction for e in eps}
    assert instructions == {"put carrot on plate", "put cup from counter or drying rack into sink",
                            "flip pot upright which is in sink", "turn lever vertical to front"}
    for e in eps:
        assert e.num_steps == 10 and e.state.shape == (10, 7) and e.action.shape == (10, 7)
        assert np.isfinite(e.state).all() and np.isfinite(e.action).all()
        assert e.meta["is_first_ok"]
    frames = eps[4].frames
    assert frames.shape == (10, 64, 64, 3) and frames.dtype == np.uint8 and frames.std() > 10  # real images
    # Grasp onsets from the commanded gripper: most debug clips close the gripper within their 10 steps.
    onsets = {e.id: grasp_release(e.gripper_command)[0] for e in eps}
    with_grasp = [e for e in eps if onsets[e.id] is not None]
    assert len(with_grasp) == 19  # counted by hand from action[:, 6] of the 25 clips
    carrot = next(e for e in eps if e.id.endswith("put_carrot_on_plate_val_2"))
    assert onsets[carrot.id] == 9  # action[:, 6] = 1 ... 1, 0.56, 0.0
    # The measured opening falls after the command wherever the clip shows it.
    e = next(e for e in eps if e.id.endswith("put_cup_from_counter_or_drying_rack_into_sink_val_2"))
    g = onsets[e.id]
    assert g == 5 and e.state[g + 2, 6] < e.state[g, 6] - 0.1


def test_feature_spec_follows_features_json(rlds_dir):
    spec = load_feature_spec(rlds_dir / "features.json")
    assert spec["steps/observation/state"] == {"kind": "tensor", "shape": (7,), "dtype": "float32", "in_steps": True}
    assert spec["steps/observation/image_0"]["kind"] == "image"
    assert spec["steps/observation/image_0"]["encoding"] == "jpeg"
    assert spec["steps/language_instruction"]["kind"] == "text"
    assert spec["episode_metadata/file_path"]["in_steps"] is False


def test_rlds_other_camera_and_missing_split(rlds_dir, tmp_path):
    ep = next(read_rlds(rlds_dir, camera=1))
    assert ep.frames.shape == (10, 64, 64, 3)
    with pytest.raises(DataError, match="camera 7"):
        next(read_rlds(rlds_dir, camera=7))
    with pytest.raises(DataError, match="no \\*-train.tfrecord"):
        next(read_rlds(tmp_path))


def test_raw_layout_reader_applies_latency_shift_before_2021_07_23(raw_root):
    eps = {e.id: e for e in read_raw(raw_root)}
    assert sorted(eps) == ["toykitchen1_put_spoon_2021-06-01_10-00-00_traj_group0_traj0",
                           "toykitchen2_put_spoon_2022-03-04_11-22-33_traj_group0_traj0",
                           "toykitchen2_put_spoon_2022-03-04_11-22-33_traj_group0_traj1"]
    new = eps["toykitchen2_put_spoon_2022-03-04_11-22-33_traj_group0_traj0"]
    assert new.instruction == "put the spoon in the pot"  # first line, the confidence line dropped
    assert new.num_steps == N_FRAMES and len(new.action) == N_FRAMES - 1 and not new.meta["latency_shift"]
    assert new.frames.shape == (N_FRAMES, 24, 32, 3)
    assert np.allclose(new.frames.reshape(N_FRAMES, -1).mean(1), 20 * np.arange(N_FRAMES) + 10, atol=2)
    assert grasp_release(new.gripper_command) == (GRASP, RELEASE)
    assert not new.has_depth

    old = eps["toykitchen1_put_spoon_2021-06-01_10-00-00_traj_group0_traj0"]
    assert old.meta["latency_shift"] and old.meta["collected"] == "2021-06-01T10:00:00"
    # Bridge's rule: drop the first frame/state and the last action, so action t pairs with frame t + 1.
    assert old.num_steps == N_FRAMES - 1 and len(old.action) == N_FRAMES - 2
    assert np.allclose(old.frames.reshape(N_FRAMES - 1, -1).mean(1), 20 * np.arange(1, N_FRAMES) + 10, atol=2)
    np.testing.assert_allclose(old.state, new.state[1:])
    np.testing.assert_allclose(old.action, new.action[:-1])
    assert old.has_depth
    np.testing.assert_allclose(old.depth[:, 0, 0], (500 + 10 * np.arange(1, N_FRAMES)) / 1000.0)


def test_raw_reader_errors_name_the_folder(raw_root):
    traj = next(raw_root.glob("toykitchen2/**/traj1"))
    (traj / "images0" / f"im_{N_FRAMES - 1}.jpg").unlink()
    with pytest.raises(DataError, match="traj1"):
        list(read_raw(raw_root))
    with pytest.raises(DataError, match="no such folder"):
        list(read_raw(raw_root / "nope"))


def test_collection_date_rule(tmp_path):
    assert collection_date(tmp_path / "2021-07-22_23-59-59" / "raw" / "traj_group0" / "traj0").day == 22
    assert collection_date(tmp_path / "undated" / "raw" / "traj_group0" / "traj0") is None
    # Undated folder: the first obs time stamp, when it is a Unix time.
    assert collection_date(tmp_path / "undated" / "raw" / "g" / "t", np.array([1.6e9])).year == 2020


def test_numpy_format_reader(numpy_root):
    eps = list(read_numpy(numpy_root))
    assert [e.id for e in eps] == ["toykitchen2_pick_cup_train_0", "toykitchen2_pick_cup_train_1"]
    e = eps[0]
    assert e.instruction == "pick up the blue cup" and e.source == "bridge_numpy"
    assert e.num_steps == N_FRAMES and e.action.shape == (N_FRAMES - 1, 7) and e.state.shape == (N_FRAMES, 7)
    assert e.frames.shape == (N_FRAMES, 24, 32, 3)
    assert np.array_equal(e.frames[:, 0, 0, 0], 20 * np.arange(N_FRAMES) + 10)
    assert grasp_release(e.gripper_command) == (GRASP, RELEASE)

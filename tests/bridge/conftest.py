"""Fixtures for the Bridge curation tests: small folders in Bridge's raw and numpy formats, the real RLDS file."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

RLDS_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "bridge_rlds_debug"

N_FRAMES = 8
GRASP = 3  # first frame commanded closed
RELEASE = 6  # first frame commanded open again


def bridge_arrays(n: int = N_FRAMES, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """full_state (n, 7) and actions (n - 1, 7) of a pick: close at GRASP, reopen at RELEASE."""
    rng = np.random.default_rng(seed)
    state = np.zeros((n, 7))
    state[:, :3] = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0) + [0.3, 0.0, 0.1]
    state[:, 6] = 1.0
    state[GRASP + 2: RELEASE + 2, 6] = 0.6  # the measured opening follows the command two frames late
    actions = np.zeros((n - 1, 7))
    actions[:, :3] = np.diff(state[:, :3], axis=0)
    actions[:, 6] = 1.0
    actions[GRASP:RELEASE, 6] = 0.0
    return state, actions


def frame_image(t: int, h: int = 24, w: int = 32) -> np.ndarray:
    """A frame whose mean brightness encodes its index t (JPEG keeps the mean)."""
    return np.full((h, w, 3), 20 * t + 10, np.uint8)


def write_raw_trajectory(traj: Path, n: int = N_FRAMES, depth: bool = False, lang: str | None = "put the spoon in the pot") -> None:
    """One trajectory folder in Bridge's raw layout: images0/im_<t>.jpg, obs_dict.pkl, policy_out.pkl, lang.txt."""
    from PIL import Image

    (traj / "images0").mkdir(parents=True)
    for t in range(n):
        Image.fromarray(frame_image(t)).save(traj / "images0" / f"im_{t}.jpg", quality=95)
    state, actions = bridge_arrays(n)
    obs = {"full_state": state, "eef_transform": np.repeat(np.eye(4)[None], n, 0), "time_stamp": np.arange(n) * 0.2,
           "qpos": np.zeros((n, 6))}
    (traj / "obs_dict.pkl").write_bytes(pickle.dumps(obs))
    policy = [{"actions": a, "new_robot_transform": np.eye(4), "policy_type": "VRTeleopPolicy"} for a in actions]
    (traj / "policy_out.pkl").write_bytes(pickle.dumps(policy))
    if lang is not None:
        (traj / "lang.txt").write_text(f"{lang}\nconfidence: 1\n")
    if depth:
        (traj / "depth_images0").mkdir()
        for t in range(n):
            Image.fromarray(np.full((24, 32), 500 + 10 * t, np.uint16)).save(traj / "depth_images0" / f"im_{t}.png")


@pytest.fixture
def raw_root(tmp_path: Path) -> Path:
    """A raw-layout folder: one trajectory before the 2021-07-23 latency fix (with depth), two after."""
    root = tmp_path / "bridge_raw"
    write_raw_trajectory(root / "toykitchen1" / "put_spoon" / "2021-06-01_10-00-00" / "raw" / "traj_group0" / "traj0",
                         depth=True)
    for i in (0, 1):
        write_raw_trajectory(root / "toykitchen2" / "put_spoon" / "2022-03-04_11-22-33" / "raw" / "traj_group0" / f"traj{i}")
    return root


@pytest.fixture
def numpy_root(tmp_path: Path) -> Path:
    """Bridge's numpy format: train/out.npy with two trajectory dicts as its converter writes them."""
    trajs = []
    for k in range(2):
        state, actions = bridge_arrays(seed=k)
        frames = [frame_image(t) for t in range(N_FRAMES)]
        obs = [{"images0": frames[t], "state": state[t], "time_stamp": 0.2 * t} for t in range(N_FRAMES - 1)]
        nxt = [{"images0": frames[t + 1], "state": state[t + 1], "time_stamp": 0.2 * (t + 1)} for t in range(N_FRAMES - 1)]
        trajs.append({"observations": obs, "next_observations": nxt, "actions": list(actions),
                      "terminals": [0] * (N_FRAMES - 1), "language": ["pick up the blue cup"]})
    out = tmp_path / "bridge_numpy" / "toykitchen2" / "pick_cup" / "train"
    out.mkdir(parents=True)
    np.save(out / "out.npy", np.array(trajs, dtype=object), allow_pickle=True)
    return tmp_path / "bridge_numpy"


@pytest.fixture
def rlds_dir() -> Path:
    """The real 25-episode RLDS debug copy, or a skip if the shared data is absent."""
    if not (RLDS_DIR / "features.json").is_file():
        pytest.skip(f"real Bridge RLDS debug data not found at {RLDS_DIR}")
    return RLDS_DIR

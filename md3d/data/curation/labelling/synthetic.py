"""Synthetic episodes dressed as Bridge episodes, so the labelling pipeline can be checked against exact labels.

The rendered depth, K and gripper colour go with the frames; the proprioceptive state is the true gripper
track in a made-up robot base frame (a fixed rigid transform of the camera frame) with a measured opening
that follows the command one frame late, as a real gripper does.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from md3d.data.curation.bridge import BridgeEpisode
from md3d.data.episodes.schema import Episode

SOURCE = "bridge_synthetic"


def _base_from_camera() -> tuple[np.ndarray, np.ndarray]:
    """A fixed camera->robot-base rigid transform (rotation, translation in metres)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", [110.0, 5.0, -30.0], degrees=True).as_matrix(), np.array([0.3, -0.1, 0.5])


def bridge_episode_from_sample(sample: Any, episode_id: str) -> BridgeEpisode:
    """A BridgeEpisode (frames, depth, K, state, actions, instruction) from a `md3d.data.synthetic.world` sample."""
    ep: Episode = sample.episode
    R, t = _base_from_camera()
    xyz = ep.gripper.astype(np.float64) @ R.T + t
    closed = ep.closed.astype(bool)
    opening = np.where(np.concatenate([[False], closed[:-1]]), 0.6, 1.0)
    state = np.zeros((ep.num_frames, 7), np.float32)
    state[:, :3], state[:, 6] = xyz, opening
    action = np.zeros((ep.num_frames, 7), np.float32)
    action[:-1, :3] = np.diff(xyz, axis=0)
    action[:, 6] = np.where(closed, 0.0, 1.0)
    return BridgeEpisode(
        id=episode_id, source=SOURCE, instruction=ep.instruction, state=state, action=action,
        frames=ep.frames, depth=np.stack([f.depth for f in sample.frames]), K=ep.K, fps=ep.meta["fps"],
        meta={"gripper_rgb": list(ep.meta["gripper_rgb"]), "scene_seed": ep.meta["scene_seed"]},
    )


def synthetic_bridge_episode(seed: int, world: Any = None, episode_id: str | None = None) -> tuple[BridgeEpisode, Episode]:
    """The Bridge-style episode of synthetic scene `seed` and its exactly labelled ground truth."""
    from md3d.data.synthetic.world import generate

    sample = generate(seed, world)
    return bridge_episode_from_sample(sample, episode_id or str(seed)), sample.episode


def iter_synthetic_bridge(num_episodes: int, seed: int = 0, world: Any = None,
                          indices: range | None = None) -> Iterator[BridgeEpisode]:
    """Bridge-style synthetic episodes i in `indices` (default all), seeded like md3d.data.synthetic.world's source."""
    from md3d.data.synthetic.world import episode_seed

    for i in indices if indices is not None else range(num_episodes):
        yield synthetic_bridge_episode(episode_seed(seed, i), world, f"{seed}_{i:06d}")[0]

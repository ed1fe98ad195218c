"""Grasp and release frames from the commanded gripper, checked against the measured gripper opening."""

from __future__ import annotations

import numpy as np

from md3d.data.curation.filters import GRASP_UNCONFIRMED, NO_GRASP, NO_RELEASE, Rejected


def grasp_release(command: np.ndarray, threshold: float = 0.5) -> tuple[int | None, int | None]:
    """First open->closed change of `command` (1 open, 0 closed) and the next closed->open change.

    Returns (grasp, release): `grasp` is the first frame commanded closed after an open frame, `release`
    the first frame commanded open again after it; either is None when absent.
    """
    closed = np.asarray(command, dtype=np.float64) < threshold
    onsets = np.flatnonzero(closed[1:] & ~closed[:-1]) + 1
    if onsets.size == 0:
        return None, None
    grasp = int(onsets[0])
    reopen = np.flatnonzero(~closed[grasp:])
    return grasp, (grasp + int(reopen[0])) if reopen.size else None


def closed_flags(num_frames: int, grasp: int, release: int | None) -> np.ndarray:
    """(T,) bool: closed from the grasp frame up to (not including) the release frame."""
    t = np.arange(num_frames)
    return (t >= grasp) & (t < (num_frames if release is None else release))


def state_confirms_grasp(opening: np.ndarray, grasp: int, lookahead: int = 3, min_drop: float = 0.05) -> bool | None:
    """Whether the measured opening falls within `lookahead` frames after the grasp command.

    None when no frame after the grasp exists to check (e.g. a clip cut right at the grasp).
    """
    opening = np.asarray(opening, dtype=np.float64)
    after = opening[grasp + 1: grasp + 1 + lookahead]
    if after.size == 0:
        return None
    return bool(opening[grasp] - after.min() >= min_drop)


def find_events(
    command: np.ndarray,
    opening: np.ndarray | None,
    num_frames: int,
    require_release: bool = False,
    check_state: bool = True,
    min_drop: float = 0.05,
    threshold: float = 0.5,
) -> tuple[int, int | None]:
    """Grasp and release frames of an episode, or Rejected (no_grasp, no_release, grasp_unconfirmed)."""
    grasp, release = grasp_release(command, threshold)
    if grasp is None or grasp >= num_frames:
        raise Rejected(NO_GRASP, "the gripper command never goes from open to closed")
    if release is None and require_release:
        raise Rejected(NO_RELEASE, f"closed at frame {grasp} and never reopened")
    if check_state and opening is not None:
        ok = state_confirms_grasp(opening, grasp, min_drop=min_drop)
        if ok is False:
            raise Rejected(GRASP_UNCONFIRMED, f"measured opening does not fall after the command at {grasp}")
    return grasp, release

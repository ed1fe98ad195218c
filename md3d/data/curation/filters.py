"""Quality filters of curation: the rejection reasons, their thresholds, and the exception that carries them."""

from __future__ import annotations

from dataclasses import dataclass

# Labelling stages in the order they run (timed per episode, reported in this order).
STAGES = ("events", "pointmap", "gripper", "object", "validation")

# Reasons an episode is rejected; the summary table counts each one.
NO_GRASP = "no_grasp"
NO_RELEASE = "no_release"
GRASP_UNCONFIRMED = "grasp_unconfirmed"
LOST_GRIPPER = "lost_gripper"
GRIPPER_JUMP = "gripper_jump"
GROUNDING_FAILED = "grounding_failed"
EMPTY_MASK = "empty_mask"
NO_GEOMETRY = "no_geometry"
ALIGNMENT = "alignment_rmse"
TOO_SHORT = "too_short"
REASONS = (NO_GRASP, NO_RELEASE, GRASP_UNCONFIRMED, LOST_GRIPPER, GRIPPER_JUMP, GROUNDING_FAILED, EMPTY_MASK,
           NO_GEOMETRY, ALIGNMENT, TOO_SHORT)


class Rejected(Exception):
    """An episode fails a quality filter; `reason` is one of REASONS, `detail` says by how much."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail
        self.seconds: dict[str, float] = {}

    def __reduce__(self) -> tuple:  # keep reason/detail/seconds across worker processes
        return (_rebuild, (self.reason, self.detail, self.seconds))


def _rebuild(reason: str, detail: str, seconds: dict[str, float]) -> Rejected:
    rej = Rejected(reason, detail)
    rej.seconds = seconds
    return rej


@dataclass
class QualityConfig:
    """Thresholds of the quality filters (distances relative to the scene's median depth unless noted)."""

    min_steps: int = 4
    require_release: bool = False
    check_gripper_state: bool = True
    min_state_drop: float = 0.05
    max_gap: int = 3
    max_missing_frac: float = 0.3
    max_jump: float = 0.25
    max_alignment_rmse: float | None = 0.03  # metres, in the proprioceptive state's units
    min_mask_pixels: int = 6

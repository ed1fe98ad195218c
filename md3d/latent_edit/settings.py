"""The latent edit's settings (a backbone config's `gripper_latent:` and `object_latent:` blocks), torch-free so
the typed configs (md3d.models.config) and their Hydra schemas import without the latent code."""

from __future__ import annotations

from dataclasses import dataclass

from md3d.errors import InputError

BIAS_UNITS = ("scaled", "absolute")
OBJECT_SOURCES = ("keep", "erase")


@dataclass
class GripperLatentConfig:
    """Where the gripper vector and its open/closed biases come from (fixed vectors: no new parameters).

    vector_file: a (C,) .npy file with a stored gripper vector; None pools the first frame's gripper circle.
    bias_scale: default biases are +bias_scale (open) and -bias_scale (closed) in every channel.
    bias_units: scaled (default) measures bias_scale in the VAE's scaled, unit-variance latent units, so
    it has the same relative strength on SVD's unscaled image latent as on CogVideoX's scaled one;
    absolute adds bias_scale as-is to whatever latent the backbone conditions on (exports before v2).
    open_bias_file / closed_bias_file: (C,) .npy files overriding the default biases (used as-is).
    """

    vector_file: str | None
    bias_scale: float
    bias_units: str
    open_bias_file: str | None
    closed_bias_file: str | None

    def __post_init__(self) -> None:
        if self.bias_units not in BIAS_UNITS:
            raise InputError(f"gripper_latent.bias_units must be one of {', '.join(BIAS_UNITS)}, "
                             f"got {self.bias_units!r}")
        self.bias_scale = float(self.bias_scale)


@dataclass
class ObjectLatentConfig:
    """What happens to the object's first-frame cells in the later condition frames.

    source: keep (the paper: every frame is the first latent with the vectors overlaid, so the object
    also stays painted at its start) | erase (a measured variant: its start cells are first filled with
    the mean latent of the ring of cells around them, the table it stands on, and the object is then
    painted where the trajectory puts it, so the condition shows one object, not two).
    """

    source: str

    def __post_init__(self) -> None:
        if self.source not in OBJECT_SOURCES:
            raise InputError(f"object_latent.source must be one of {', '.join(OBJECT_SOURCES)}, got {self.source!r}")

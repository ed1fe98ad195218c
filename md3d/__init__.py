"""md3d: ManipDreamer3D, occupancy-aware 3D trajectories to trajectory-conditioned manipulation videos."""

__version__ = "0.1.0"

from md3d.utils.quiet import silence_known_noise as _silence_known_noise  # noqa: E402

_silence_known_noise()

"""md3d: ManipDreamer3D, occupancy-aware 3D trajectories to trajectory-conditioned manipulation videos."""

__version__ = "0.1.0"

"""Figures and videos: each part owns a module here (planning, occupancy, overlay, video, report)."""

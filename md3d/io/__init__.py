"""File formats shared by every part: videos and images at the uint8 RGB boundary."""

from md3d.io.image import read_image, write_image
from md3d.io.video import read_video, resize_video, write_video

__all__ = ["read_video", "resize_video", "write_video", "read_image", "write_image"]

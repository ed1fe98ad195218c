# Measured depth (RGB-D camera): a 16-bit PNG (metres = value / depth_scale) or a .npy in metres.
_target_: md3d.perception.sources.DepthSource
depth: ???
depth_scale: 1000.0     # 1000 for millimetre PNGs, 5000 for TUM
intrinsics: ???         # [fx, fy, cx, cy], a 3x3 .npy, or a JSON (Open3D camera layout or {fx, fy, cx, cy})

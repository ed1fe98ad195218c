# Bridge's depth_images0 (16-bit PNG in mm: source.depth_scale) with the C920 intrinsics prior at 640x480
# (SimplerEnv's calibration; Bridge ships no intrinsics), scaled to the frame size.
_target_: md3d.data.curation.labelling.pointmaps.DepthPointMaps
intrinsics: [623.588, 623.588, 319.501, 239.545]
intrinsics_size: [640, 480]
min_depth: 0.05
max_depth: 3.0

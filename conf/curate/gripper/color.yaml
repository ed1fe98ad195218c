# Weight-free finger detector for a gripper of known colour (synthetic episodes carry meta.gripper_rgb).
_target_: md3d.data.curation.labelling.gripper.ColorFingerDetector
rgb: null
min_cos: 0.995
min_brightness: 0.25
palm_frac: 0.7

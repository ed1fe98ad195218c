# Colour tracker for synthetic episodes (their meta carries gripper_rgb / object_rgb).
_target_: md3d.eval.trackers.ColorTracker
tolerance: 60.0     # RGB distance to the part's colour at the pixel's best-fitting shading
min_pixels: 2       # smallest blob kept
shading: true
max_jump: null      # pixels; a nearer-than-this blob is required once tracking started (null: any)
anchor: true        # keep the frame-0 offset between query point and blob centroid (tracks the point, not the blob)
merge_radius: 2     # blobs closer than this (pixels) are one part (an occluder splits a carried object)

# Colour tracker for synthetic episodes (their meta carries gripper_rgb / object_rgb).
_target_: md3d.eval.trackers.ColorTracker
space: chroma          # chroma: shading-invariant chromaticity match; rgb: plain RGB distance
tolerance: null        # null: 0.1 (chroma) / 40 (rgb)
brightness: [0.3, 1.2] # chroma only: pixel brightness / target brightness range (shading 0.38-1)
min_pixels: 2          # smallest blob kept
max_jump: null         # pixels; once tracking, a farther blob is ignored (null: any)
anchor: true           # keep the frame-0 offset between query point and blob centroid (track the point)
merge_radius: 2        # blobs closer than this (pixels) are one part (an occluder splits a carried object)
points: {robot: bottom} # per part: centroid, or bottom (centroid of the blob's lowest rows: the fingertips)
band: 3                 # rows of the "bottom" band
max_area_ratio: 4.0     # a blob larger than this times the part's frame-0 blob is another same-coloured region

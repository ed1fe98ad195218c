# Weight-free (default): depth jumps + concave folds of the surface separate touching objects; the clicked
# component of the frame's label map (cached: a second click on the same frame reuses it).
_target_: md3d.perception.segmenters.ConvexitySegmenter
min_height: 0.006       # foreground: points this far above the support plane, as a fraction of their depth
max_jump: 0.02          # boundary: relative depth jump between neighbouring pixels
fold_deg: 45.0          # boundary: normals fold_step px apart turning towards each other by more than this
normal_step: 2.0        # pixels (at 640 px width) between the points a normal is taken from
smooth: 1.0             # pixels (at 640 px width) of edge-aware smoothing of the points before (sensor noise)
fold_step: 6.0          # pixels (at 640 px width) between the normals compared
concavity: 0.2          # how strongly the normals must converge across the fold (per unit distance)
grazing_deg: 75.0       # boundary: surfaces seen at more than this incidence (a sensor's ramp across an edge)
split_tops: true        # a component holding several tops (heights apart, or one height cut at a neck) is one object per top
top_neck: 0.6           # a top's footprint is cut where it narrows below this share of its parts' depth (two cans in contact)
top_share: 0.01         # a top must hold this share of its component (and min_component) to count
mixed_radius: 4.0       # pixels (at 640 px width) searched for the surfaces an edge pixel may belong to (0 = off)
hole_radius: 8.0        # pixels (at 640 px width) around the mask where pixels without depth may join it by colour (0 = off)
hole_colour: 30.0       # ... if their colour is within this (0..255, largest channel) of the mask's nearest pixel
colour_edge: null       # optional colour cue: a 0..255 colour step that is a boundary too (null = off)
close_gaps: 1.0         # pixels (at 640 px width) of gap between boundary pieces bridged (morphological closing)
close_flying: false     # flying (edge-mixture) pixels count as boundary pieces for that closing (dev seeds: 77.8% vs 80.8%)
min_component: 0.0002   # components smaller than this fraction of the image are boundary pixels
click_radius: 4.0       # pixels (at 640 px width) searched around the click
fill_holes: true        # pixels without depth enclosed by the mask belong to it
container_merge: true   # a low component inside another (a cup's inner bottom) is that container
noise_baseline: 3.0     # normals/folds from points at least this many noise stds apart (noisy, far frames)
noise_sigmas: 4.0       # foreground also clears this many times the support plane's measured noise
wall_band: 0.015        # points this close to a wall/panel plane (fraction of depth) are background

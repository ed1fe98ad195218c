# Weight-free: the connected 3D component above the support plane that holds the object click.
_target_: md3d.perception.segmenters.GeometricSegmenter
cell_size: 0.25   # connectivity cell, in grid voxels
min_height: 1.5   # points closer to the table than this many cells are the table
click_radius: 4   # pixels searched around the click for a point above the table
close_holes: true
background_share: 0.5   # other planes this large relative to the support (walls, panels) are background

# Weight-free: the connected 3D component above the support plane under the click (md3d.perception).
# Cells of cell_size x (median depth / 64), finer than perception's default grid scale.
_target_: md3d.perception.segmenters.GeometricSegmenter
cell_size: 1.0
min_height: 1.5
click_radius: 4

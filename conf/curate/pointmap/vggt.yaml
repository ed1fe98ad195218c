# The paper's choice: VGGT over the whole clip (needs the `vggt` package and a local checkpoint; up to scale).
_target_: md3d.data.labelling.pointmaps.VGGTPointMaps
checkpoint_dir: ???
device: cpu
min_confidence: 1.0

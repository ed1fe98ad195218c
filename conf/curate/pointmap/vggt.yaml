# The paper's choice: VGGT over the whole clip (needs the `vggt` package and a local checkpoint; up to scale).
_target_: md3d.data.curation.labelling.pointmaps.VGGTPointMaps
checkpoint_dir: ???     # VGGT-1B weights (config.json + model.safetensors, or model.pt)
device: cpu
min_confidence: 1.0
conf_percentile: 20.0   # also drop the least confident 20% of pixels
resolution: 518
static_camera: false    # true: ignore predicted extrinsics (Bridge cameras do not move)

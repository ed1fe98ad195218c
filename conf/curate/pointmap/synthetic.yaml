# Exact rendered depth and the episode's own K (synthetic episodes).
_target_: md3d.data.curation.labelling.pointmaps.DepthPointMaps
intrinsics: null
name: synthetic

# Exact depth from the synthetic world: depth (.npy metres or array) + K; both null = md3d.data's demo scene.
_target_: md3d.perception.sources.SyntheticSource
depth: null
K: null

"""Bridge curation's labelling stages (paper: "3D Trajectory Data Curation"), each a swappable component.

pointmaps (stage 1), gripper (2), events (3), instruction + grounding + objects (4, 5), the quality
filters of `md3d.data.curation.filters` (6), validation (7); `labeller.BridgeLabeller` runs them in order and `source.BridgeSource` feeds the curation
runner. Modules import their heavy dependencies lazily.
"""

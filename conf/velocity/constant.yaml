# Constant speed along each stage (frames equally spaced in arc length).
defaults:
  - /schema/velocity/constant@_here_   # md3d.planning.PlannerConfig's types (md3d.utils.schema)
  - _self_
name: constant

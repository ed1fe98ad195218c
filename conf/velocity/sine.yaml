# The paper's default: speed along each stage follows half a sine wave (zero at both ends).
defaults:
  - /schema/velocity/sine@_here_   # md3d.planning.PlannerConfig's types (md3d.utils.schema)
  - _self_
name: sine

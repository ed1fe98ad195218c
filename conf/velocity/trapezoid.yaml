# Constant acceleration, cruise, constant deceleration.
defaults:
  - /schema/velocity/trapezoid@_here_   # md3d.planning.PlannerConfig's types (md3d.utils.schema)
  - _self_
name: trapezoid
ramp: 0.25                 # fraction of each stage spent accelerating (and again decelerating), in (0, 0.5]

# Minimum-jerk (quintic) progress 10u^3 - 15u^4 + 6u^5.
defaults:
  - /schema/velocity/minjerk@_here_   # md3d.planning.PlannerConfig's types (md3d.utils.schema)
  - _self_
name: minjerk

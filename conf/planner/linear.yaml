# Baseline for ablations: straight lines start -> grasp -> place -> start, ignoring the occupancy.
defaults:
  - /schema/planner/linear@_here_   # md3d.planning.PlannerConfig's types (md3d.utils.schema)
  - _self_
name: linear               # astar_chomp | astar | linear
points_per_path: 48

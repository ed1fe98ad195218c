# Ablation: the A* paths as they are, no optimisation. Sizes are in voxels.
defaults:
  - /schema/planner/astar@_here_   # md3d.planning.PlannerConfig's types (md3d.utils.schema)
  - _self_
name: astar                # astar_chomp | astar (no optimisation) | linear (straight lines)
clearance_vox: 2.0         # A* keeps the gripper point farther than this from occupied voxel centres
object_radius_vox: null    # carried object's radius; null = bounding radius of the object's voxels
astar_heuristic: euclidean # euclidean | octile (tighter, same paths, fewer expansions)

# The paper's planner: A* per stage, then the Eq. 1-5 optimisation (Adam, lr 0.1, fixed iterations).
# Sizes are in voxels. Read by md3d.planning.make_config(planner_cfg, velocity_cfg).
defaults:
  - /schema/planner/astar_chomp@_here_   # md3d.planning.PlannerConfig's types (md3d.utils.schema)
  - _self_
name: astar_chomp          # astar_chomp | astar (no optimisation) | linear (straight lines)
clearance_vox: 2.0         # A* keeps the gripper point farther than this from occupied voxel centres
safe_distance_vox: 2.0     # d_safe of the collision hinge max(0, d_safe - SDF)
points_per_path: 48        # the A* path is resampled to this many points (about 1 per voxel if shorter)
iterations: 200
lr: 0.1
w_len: 1.0
w_acc: 5.0
w_cur: 1.0
w_col: 10.0
curvature_eps: 1.0e-6
object_radius_vox: null    # carried object's radius; null = bounding radius of the object's voxels
astar_heuristic: euclidean # euclidean | octile (tighter, same paths, fewer expansions)

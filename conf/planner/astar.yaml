# Ablation: the A* paths as they are, no optimisation. Sizes are in voxels.
name: astar                # astar_chomp | astar (no optimisation) | linear (straight lines)
clearance_vox: 2.0         # A* keeps the gripper point farther than this from occupied voxel centres
object_radius_vox: null    # carried object's radius; null = bounding radius of the object's voxels
astar_heuristic: euclidean # euclidean | octile (tighter, same paths, fewer expansions)

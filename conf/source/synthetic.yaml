# The procedural tabletop world (md3d.data.synthetic.world): exact labels, Open3D ray-cast frames.
_target_: md3d.data.synthetic.world.SyntheticSource
num_episodes: ${num_episodes}
seed: ${seed}
world:
  image_size: [128, 128]   # rendered (height, width), 64-256 px
  num_frames: 14           # frames per episode (the plan's length)
  fps: 5.0                 # Bridge records at 5 Hz
  grid_size: 64            # exact occupancy voxels per axis (camera frame)
  gripper_radius: ${gripper_radius}  # curate.yaml's (metres), stored as meta.gripper_radius
  max_attempts: 8          # scenes redrawn when the planner finds no path
  nthreads: 0              # Open3D ray-casting threads (0 = all)
  planner: ${planner}
  velocity: ${velocity}
  scene: {}                # md3d.data.synthetic.scene_gen.SceneConfig overrides (object counts, camera ranges, ...)
  counterfactual: none     # other_object: a distractor is the object picked (the first frame does not say which)

# Scene perception CLI (python -m md3d.perception ...). sample.yaml reuses these keys.
#   python -m md3d.perception image=IMG scene=depth scene.depth=D scene.depth_scale=1000 \
#     scene.intrinsics=[fx,fy,cx,cy] object=[u,v] target=[u,v] gripper=[u,v] out_dir=DIR
defaults:
  - scene: depth          # depth | vggt | depth_model | synthetic  (where the point map comes from)
  - segmenter: geometric  # geometric | sam
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

image: ???              # RGB image file
object: ???             # [u, v] click on the object to move
target: ???             # [u, v] click where it should be placed
gripper: null           # [u, v] click on the gripper, or
gripper_xyz: null       # [x, y, z] gripper start in camera coordinates (metres if the source is metric)
grasp: null             # [u, v] optional affordance click (default: the object's centre)
box: null               # [u0, v0, u1, v1] optional box around the object
out_dir: outputs/perception
overwrite: false        # replace an earlier md3d output in out_dir (a folder with other files is never replaced)
limits:                 # inputs that cannot fit in memory are refused up front; raise a limit here
  max_grid_cells: 16777216    # grid.shape product (256^3)
  max_image_pixels: 16777216  # image width x height (4096 x 4096)
  max_frames: 1024            # frames to generate / rows of a trajectory file (sample.py)

grid:                   # md3d.perception.GridConfig; lengths in voxels
  shape: [64, 64, 64]
  bounds: null          # [[xmin, ymin, zmin], [xmax, ymax, zmax]] camera metres; null = robust box of the points
  margin: 0.1           # fraction of the robust extent added on every side
  percentile: [1.0, 99.0]
  densify: extrude      # extrude | poisson | none
  extrude: 4            # voxels filled behind every surface voxel along its camera ray
  edge_threshold: 0.03  # flying pixels: relative depth range in a 3x3 window above this
  min_confidence: 0.0
  plane_distance: 0.5   # support-plane RANSAC inlier distance
  plane_iterations: 500
  num_planes: 3
  up_hint: [0.0, -1.0, 0.0]   # rough "up" in the camera frame; the table normal lies within max_tilt_deg of it
  max_tilt_deg: 60.0
  clear_gripper: true   # with a gripper click: its connected component (gripper + arm) is not an obstacle
  poisson_depth: 8
  poisson_density_quantile: 0.05
  seed: 0

hydra:
  run:
    dir: .
  output_subdir: null

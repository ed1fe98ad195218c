# Scene perception CLI (python -m md3d.perception ...). sample.yaml reuses these keys.
#   python -m md3d.perception image=IMG scene=depth scene.depth=D scene.depth_scale=1000 \
#     scene.intrinsics=[fx,fy,cx,cy] object=[u,v] target=[u,v] gripper=[u,v] out_dir=DIR
defaults:
  - perception_schema       # md3d.perception.config.PerceptionCommand's keys and types
  - scene: depth          # depth | vggt | depth_model | synthetic  (where the point map comes from)
  - segmenter: convexity  # convexity | geometric (old: height-only 3D components) | sam
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

image: ???              # RGB image file
object: ???             # [u, v] click on the object to move
target: ???             # [u, v] click where it should be placed
gripper: null           # [u, v] click on the gripper, or
gripper_xyz: null       # [x, y, z] gripper start in camera coordinates (metres if the source is metric)
gripper_height: null    # with gripper=[u,v] a click on the TABLE below the gripper: start = that point + this
                        # height along the table normal (metres; scene units for up-to-scale sources)
grasp: null             # [u, v] optional affordance click (default: the object's centre)
box: null               # [u0, v0, u1, v1] optional box around the object
object_points: null     # [[u, v, 1], [u, v, 0], ...] further clicks fixing the mask: 1 on the object, 0 not on it
out_dir: outputs/perception
overwrite: false        # replace an earlier md3d output in out_dir (a folder with other files is never replaced)
limits:                 # inputs that cannot fit in memory are refused up front; raise a limit here
  max_grid_cells: 16777216    # grid.shape product (256^3)
  max_image_pixels: 16777216  # image width x height (4096 x 4096)
  max_frames: 1024            # frames to generate / rows of a trajectory file (sample.py)

grid:                   # md3d.perception.GridConfig; lengths in voxels
  shape: [64, 64, 64]
  bounds: null          # [[xmin, ymin, zmin], [xmax, ymax, zmax]] camera metres; null = fitted (see fit)
  fit: workspace        # workspace: around the clicks on the support plane | scene: robust box of all points
  margin: 0.1           # fit=scene: fraction of the robust extent added on every side
  workspace_margin: 0.15 # fit=workspace: fraction of the clicks' span added on every side,
  workspace_min_margin: 1.0   # and at least this many object radii
  percentile: [1.0, 99.0]
  densify: extrude      # extrude | column (solid down to the support plane) | poisson | none
  extrude: 4            # voxels filled behind every surface voxel along its camera ray
  edge_threshold: 0.03  # flying pixels: relative depth range in a 3x3 window above this
  min_confidence: 0.0
  plane_band: 0.01      # support-plane inlier band, fraction of the depth
  plane_samples: 20000  # pixels (strided) the plane search looks at
  plane_iterations: 300 # orientation hypotheses for "up" (the scene's most common surface normal)
  normal_tolerance_deg: 20.0  # surfaces this close to "up" may be the support
  num_planes: 4         # parallel planes considered (table, floor, shelf, ...)
  min_plane_share: 0.05 # smallest plane kept, relative to the largest
  local_radius: 0.2     # the support under the click has the most inliers within this x image diagonal
  background_share: 0.5 # walls/panels (planes across "up") this large relative to the support are background
  up_hint: [0.0, -1.0, 0.0]   # tie-breaker only: when two orientations are about as common
  up_tie_ratio: 0.6
  clear_gripper: true   # with a gripper click: its connected component (gripper + arm) is not an obstacle
  round_fit: true       # a sphere or upright cylinder fitting the object's visible points gives its centre and size
  half_turn: true       # any other object: centred where its visible side, turned half about the vertical, hides behind the surface
  poisson_depth: 8
  poisson_density_quantile: 0.05
  seed: 0

hydra:
  help:                    # --help: the usage line of every md3d command, then Hydra's groups and keys
    app_name: python -m md3d.perception
    header: |
      usage: python -m md3d.perception [key=value ...]

      One image + clicks -> occupancy and scene files in out_dir.
  run:
    dir: .
  output_subdir: null

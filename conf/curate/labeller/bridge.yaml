# The Bridge labeller: the component groups curate/{pointmap,gripper,grounding,segmenter} plus filters.
_target_: md3d.data.curation.labelling.labeller.BridgeLabeller
pointmap: ${curate.pointmap}
gripper: ${curate.gripper}
grounding: ${curate.grounding}
segmenter: ${curate.segmenter}
gripper_radius: ${gripper_radius}  # curate.yaml's (metres; converted to scene units for up-to-scale point maps)
lift_window: 2            # finger box centre -> 3D: median of valid points in a (2w+1)^2 window
grid_size: 64             # segmentation cell scale = median depth / grid_size
min_plane_share: 0.25     # support plane: nearest plane below the grasp with >= this share of the largest's inliers
quality:
  min_steps: 4
  require_release: false  # keep clips that end holding the object (release_frame = T)
  check_gripper_state: true
  min_state_drop: 0.05    # measured opening must fall this much within 3 frames of the close command
  max_gap: 3              # frames of missing fingers filled by interpolation; longer: lost_gripper
  max_missing_frac: 0.3
  max_jump: 0.25          # largest frame-to-frame gripper move, relative to the median scene depth
  max_alignment_rmse: 0.03  # metres: Umeyama fit of the 3D track to state[:, :3]; null disables
  min_mask_pixels: 6

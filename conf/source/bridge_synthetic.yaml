# Synthetic episodes dressed as Bridge episodes (depth, K, state, actions) through the Bridge labeller with
# weight-free components: a check of the whole labelling pipeline against exact labels.
defaults:
  - /curate/labeller@labeller: bridge
  - /curate/pointmap@labeller.pointmap: synthetic
  - /curate/gripper@labeller.gripper: color
  - /curate/grounding@labeller.grounding: hint
  - /curate/segmenter@labeller.segmenter: geometric
  - _self_
_target_: md3d.data.curation.labelling.source.BridgeSource
_recursive_: false   # the labeller is built on first use, so dry runs load no model
reader: synthetic
num_episodes: ${num_episodes}
seed: ${seed}
world:
  image_size: [96, 96]
  num_frames: 14
  planner: ${planner}
  velocity: ${velocity}

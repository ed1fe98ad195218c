# Synthetic episodes dressed as Bridge episodes (depth, K, state, actions) through the Bridge labeller with
# weight-free components: a check of the whole labelling pipeline against exact labels.
defaults:
  - /curate/labeller@labeller: bridge
  - override /curate/pointmap: synthetic
  - override /curate/gripper: color
  - override /curate/grounding: hint
  - override /curate/segmenter: geometric
  - _self_
_target_: md3d.data.labelling.source.BridgeSource
reader: synthetic
num_episodes: ${oc.select:num_episodes,8}
seed: ${oc.select:seed,0}
world:
  image_size: 96
  num_frames: 14

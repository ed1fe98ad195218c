# BridgeData as RLDS `bridge_dataset` TFRecords (a TFDS folder with features.json), read without TensorFlow.
defaults:
  - /curate/labeller@labeller: bridge
  - _self_
_target_: md3d.data.curation.labelling.source.BridgeSource
_recursive_: false   # the labeller is built on first use, so dry runs load no model
reader: rlds
path: ???
split: train
camera: 0       # observation/image_<camera>
limit: null     # first N episodes only

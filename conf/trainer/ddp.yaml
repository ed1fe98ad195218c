# Data parallel over every visible GPU (webdataset splits shards by node/worker itself).
defaults:
  - gpu
  - _self_
devices: -1
num_nodes: 1
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  find_unused_parameters: false
  static_graph: false
use_distributed_sampler: false

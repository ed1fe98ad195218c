# DeepSpeed ZeRO stage 2 (optimizer + gradients sharded).
defaults:
  - gpu
  - _self_
devices: -1
num_nodes: 1
strategy:
  _target_: lightning.pytorch.strategies.DeepSpeedStrategy
  stage: 2
  offload_optimizer: false
use_distributed_sampler: false

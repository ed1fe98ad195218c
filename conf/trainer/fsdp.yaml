# Fully sharded data parallel (full fine-tuning of CogVideoX-5B); blocks are the wrapping unit.
defaults:
  - gpu
  - _self_
devices: -1
num_nodes: 1
strategy:
  _target_: lightning.pytorch.strategies.FSDPStrategy
  sharding_strategy: FULL_SHARD
  state_dict_type: sharded
  auto_wrap_policy:
    _target_: md3d.models.training.block_wrap_policy
use_distributed_sampler: false

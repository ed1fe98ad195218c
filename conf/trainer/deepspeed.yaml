# DeepSpeed ZeRO stage 2 (optimizer + gradients sharded): pip install -e .[deepspeed].
# Checkpoints hold only the trainable weights (exclude_frozen_parameters: no T5-XXL / VAE copies); resuming
# with ckpt_path=<run>/checkpoints/last.ckpt (a folder) restores them through DeepSpeed's engine.
defaults:
  - gpu
  - _self_
devices: -1
num_nodes: 1
strategy:
  _target_: lightning.pytorch.strategies.DeepSpeedStrategy
  stage: 2
  offload_optimizer: false
  exclude_frozen_parameters: true
use_distributed_sampler: false

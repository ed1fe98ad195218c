# Fully sharded data parallel (full fine-tuning of CogVideoX-5B): the denoiser's blocks (and LoRA layers)
# are the wrapping units; the frozen VAE / text encoder are left out of the sharding (md3d.models.training.
# fsdp_strategy), so frozen_dtype=bfloat16 works. Checkpoints gather the trainable weights in full on rank 0
# (state_dict_type: full); the export gathers them collectively on every rank and rank 0 writes it.
# gradient_clip_val (from cpu.yaml) clips the total norm over all shards (the root FSDP module's clip_grad_norm_).
defaults:
  - gpu
  - _self_
devices: -1
num_nodes: 1
strategy:
  _target_: md3d.models.training.fsdp_strategy
  sharding_strategy: FULL_SHARD
  state_dict_type: full
  use_orig_params: true   # units may hold frozen and trainable weights (SVD's train.mode=temporal)
  auto_wrap_policy:
    _target_: md3d.models.training.block_wrap_policy
use_distributed_sampler: false

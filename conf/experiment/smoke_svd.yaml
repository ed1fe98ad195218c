# @package _global_
# Tiny SVD on a small synthetic shard set (made on first use), a few CPU steps: `python train.py experiment=smoke_svd`.
defaults:
  - override /backbone: svd_tiny
  - override /data: synthetic
  - override /trainer: cpu
  - override /logger: csv

backbone:
  num_frames: 7         # the three-stage planner's minimum, so `sample.py ckpt=<this export>` can plan for it

data:
  train_shards: ${oc.env:MD3D_CACHE,.cache/md3d}/synthetic_smoke_32x9
  image_size: ["${backbone.height}", "${backbone.width}"]   # the backbone's size and length (one source)
  num_frames: ${backbone.num_frames}
  batch_size: 2
  num_workers: 0
  persistent_workers: false
  shuffle_buffer: 0
  generate:
    num_episodes: 6
    seed: 0
    resolution: 32
    num_frames: 9
    val_fraction: 0.34
    max_count: 4

trainer:
  max_steps: 4
  limit_val_batches: 1
  log_every_n_steps: 1

callbacks:
  checkpoint:
    every_n_train_steps: 2

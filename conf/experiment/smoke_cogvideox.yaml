# @package _global_
# Tiny CogVideoX I2V on the same synthetic shard set as smoke_svd: `python train.py experiment=smoke_cogvideox`.
defaults:
  - smoke_svd
  - override /backbone: cogvideox_tiny

backbone:
  num_frames: 9         # 1 + 4k for CogVideoX's VAE (smoke_svd sets 7); data follows by interpolation

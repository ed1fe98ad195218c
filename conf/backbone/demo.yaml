# The demo backbone of `python sample.py`: the tiny SVD (random-initialised unless ckpt= points at trained
# weights) at 14 frames, SVD's own clip length (the three-stage planner needs at least 7 frames).
defaults:
  - svd_tiny
  - _self_

num_frames: 14

# @package _global_
# ManipDreamer3D (SVD): fine-tune SVD img2vid on curated Bridge V1+V2 shards (the paper's 8.7k episodes, 9:1 split).
#   python train.py experiment=bridge_svd backbone.pretrained=/models/stable-video-diffusion-img2vid \
#     data.train_shards=/data/bridge_shards
# The paper gives no optimiser settings; these follow common SVD fine-tuning practice (full UNet, lr 1e-5,
# EDM P_mean 0.7 / P_std 1.6, 10% condition dropout for guidance).
defaults:
  - override /backbone: svd
  - override /data: bridge
  - override /trainer: ddp
  - override /logger: wandb

backbone:
  frozen_dtype: bfloat16
  train:
    mode: full
    lr: 1.0e-5
    warmup_steps: 500
    ema_decay: 0.9999
    cond_dropout: 0.1
    gradient_checkpointing: true

data:
  image_size: ["${backbone.height}", "${backbone.width}"]   # the backbone's size and length (one source)
  num_frames: ${backbone.num_frames}
  latents_backbone: null    # svd, to train from cached latents.svd.npy
  batch_size: 1
  num_workers: 6

trainer:
  max_steps: 30000
  accumulate_grad_batches: 4
  val_check_interval: 1000
  check_val_every_n_epoch: null
  limit_val_batches: 4

callbacks:
  checkpoint:
    every_n_train_steps: 2000

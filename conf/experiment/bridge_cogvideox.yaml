# @package _global_
# ManipDreamer3D (DiT): fine-tune CogVideoX-5B-I2V on curated Bridge shards, 49 frames at 480x720.
#   python train.py experiment=bridge_cogvideox backbone.pretrained=/models/CogVideoX-5b-I2V \
#     data.train_shards=/data/bridge_shards
# The paper gives no optimiser settings; these follow common CogVideoX I2V fine-tuning (full transformer,
# AdamW lr 2e-5, betas 0.9/0.95, ZeRO-2, bf16, text dropout 10%). backbone.train.mode=lora for one GPU.
defaults:
  - override /backbone: cogvideox
  - override /data: bridge
  - override /trainer: deepspeed
  - override /logger: wandb

backbone:
  train:
    mode: full
    lr: 2.0e-5
    betas: [0.9, 0.95]
    weight_decay: 1.0e-4
    warmup_steps: 200
    cond_dropout: 0.1
    gradient_checkpointing: true

data:
  image_size: ["${backbone.height}", "${backbone.width}"]   # the backbone's size and length (one source)
  num_frames: ${backbone.num_frames}
  latents_backbone: null    # cogvideox, to train from cached latents.cogvideox.npy
  batch_size: 1
  num_workers: 6

trainer:
  max_steps: 10000
  accumulate_grad_batches: 2
  val_check_interval: 1000
  check_val_every_n_epoch: null
  limit_val_batches: 2

callbacks:
  checkpoint:
    every_n_train_steps: 1000

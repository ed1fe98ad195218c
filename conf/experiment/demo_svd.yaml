# @package _global_
# The demo SVD-style model: a small SVD (same diffusers classes) at 64x64, 9 frames, trained on synthetic
# shards after its VAE was pre-trained (scripts/train_demo_models.sh runs the whole recipe):
#   python -m md3d.models.vae_pretrain experiment=demo_svd data_dir=$RUN/data/train out_dir=$RUN/vae_svd
#   python train.py experiment=demo_svd backbone.pretrained=$RUN/vae_svd hydra.run.dir=$RUN/svd
# backbone.pretrained (the VAE pre-training output) overrides `tiny`; the VAE is frozen, the UNet trains.
defaults:
  - override /backbone: svd_tiny

seed: 0
condition: edited
backbone:
  condition: ${condition}      # edited (the paper) | first_frame (ablation: the usual repeated first-frame latent)
  height: 64
  width: 64
  num_frames: 9
  noise_aug_strength: 0.02
  tiny:
    seed: 0
    unet:
      sample_size: 16
      in_channels: 8
      out_channels: 4
      down_block_types: [CrossAttnDownBlockSpatioTemporal, DownBlockSpatioTemporal]
      up_block_types: [UpBlockSpatioTemporal, CrossAttnUpBlockSpatioTemporal]
      block_out_channels: [32, 64]
      layers_per_block: 1
      cross_attention_dim: 16
      transformer_layers_per_block: 1
      num_attention_heads: [2, 2]
      addition_time_embed_dim: 4
      projection_class_embeddings_input_dim: 12
      num_frames: 9
    vae:                      # 3 blocks: 4x spatial factor, 64x64 frames -> 16x16 latents
      in_channels: 3
      out_channels: 3
      down_block_types: [DownEncoderBlock2D, DownEncoderBlock2D, DownEncoderBlock2D]
      block_out_channels: [32, 32, 64]
      layers_per_block: 1
      latent_channels: 4
      sample_size: 64
  sampling:
    num_inference_steps: 12
    guidance_scale: 1.5
    min_guidance_scale: 1.0
    fps: 5
  val:
    num_videos: 1
    num_inference_steps: 8
  train:
    mode: full
    lr: 1.0e-3
    warmup_steps: 50
    cond_dropout: 0.1
    gradient_checkpointing: false
    ema_decay: null
vae:                          # VAE pre-training (python -m md3d.models.vae_pretrain experiment=demo_svd)
  batch_size: 2
  clip_frames: 3
  lr: 2.0e-3
data:
  train_shards: ${oc.env:MD3D_DEMO_DIR,runs/demo}/data/train
  image_size: ["${backbone.height}", "${backbone.width}"]   # the backbone's size and length (one source)
  num_frames: ${backbone.num_frames}
  batch_size: 2
  num_workers: 1
  generate: null
trainer:
  max_steps: 20000
  max_time: ${oc.env:MD3D_TRAIN_TIME,"00:00:15:00"}   # the CPU budget per model (DD:HH:MM:SS)
  val_check_interval: 1000
  check_val_every_n_epoch: null
  limit_val_batches: 1
  log_every_n_steps: 20
callbacks:
  checkpoint:
    every_n_train_steps: 500

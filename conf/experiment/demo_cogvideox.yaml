# @package _global_
# The demo CogVideoX-style model: a small CogVideoX I2V (same diffusers classes) at 64x64, 9 frames
# (3 latent frames), trained on synthetic shards after its VAE was pre-trained
# (scripts/train_demo_models.sh runs the whole recipe):
#   python -m md3d.models.vae_pretrain experiment=demo_cogvideox data_dir=$RUN/data/train out_dir=$RUN/vae_cogvideox
#   python train.py experiment=demo_cogvideox backbone.pretrained=$RUN/vae_cogvideox hydra.run.dir=$RUN/cogvideox
defaults:
  - override /backbone: cogvideox_tiny

seed: 0
condition: edited
backbone:
  condition: ${condition}      # edited (the paper) | first_frame (ablation: the usual zero-padded image latent)
  height: 64
  width: 64
  num_frames: 9
  max_sequence_length: 16
  tiny:
    seed: 0
    transformer:
      num_attention_heads: 4
      attention_head_dim: 32
      in_channels: 8
      out_channels: 4
      time_embed_dim: 32
      text_embed_dim: 16
      num_layers: 6
      sample_width: 16          # latent width (64 px / 4)
      sample_height: 16
      sample_frames: 9
      patch_size: 2
      patch_size_t: null
      temporal_compression_ratio: 4
      max_text_seq_length: 16
      use_rotary_positional_embeddings: true
      use_learned_positional_embeddings: false
      ofs_embed_dim: null
    vae:                        # 3 blocks: 4x spatial, 4x temporal (9 frames -> 3 latent frames)
      in_channels: 3
      out_channels: 3
      down_block_types: [CogVideoXDownBlock3D, CogVideoXDownBlock3D, CogVideoXDownBlock3D]
      up_block_types: [CogVideoXUpBlock3D, CogVideoXUpBlock3D, CogVideoXUpBlock3D]
      block_out_channels: [16, 32, 32]
      latent_channels: 4
      layers_per_block: 1
      norm_num_groups: 4
      temporal_compression_ratio: 4
      sample_height: 64
      sample_width: 64
  sampling:
    num_inference_steps: 12
    guidance_scale: 1.0         # text guidance only; the trajectory condition is not dropped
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
vae:                          # VAE pre-training (python -m md3d.models.vae_pretrain experiment=demo_cogvideox)
  batch_size: 1
  clip_frames: 5              # 1 + 4k frames: the causal VAE's temporal layout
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

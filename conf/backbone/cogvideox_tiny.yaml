# Tiny random-initialised CogVideoX I2V (same classes) so everything runs on a CPU in seconds.
defaults:
  - cogvideox
  - _self_

pretrained: null
tiny:
  seed: 0
  transformer:
    num_attention_heads: 2
    attention_head_dim: 16
    in_channels: 8
    out_channels: 4
    time_embed_dim: 8
    text_embed_dim: 16
    num_layers: 1
    sample_width: 8
    sample_height: 8
    sample_frames: 9
    patch_size: 2
    patch_size_t: null
    temporal_compression_ratio: 4
    max_text_seq_length: 16
    use_rotary_positional_embeddings: true
    use_learned_positional_embeddings: false
    ofs_embed_dim: null
  vae:
    in_channels: 3
    out_channels: 3
    down_block_types: [CogVideoXDownBlock3D, CogVideoXDownBlock3D, CogVideoXDownBlock3D]
    up_block_types: [CogVideoXUpBlock3D, CogVideoXUpBlock3D, CogVideoXUpBlock3D]
    block_out_channels: [8, 8, 8]
    latent_channels: 4
    layers_per_block: 1
    norm_num_groups: 2
    temporal_compression_ratio: 4
    sample_height: 32
    sample_width: 32
  text_encoder:
    vocab_size: 256
    d_model: 16
    d_kv: 8
    d_ff: 32
    num_layers: 1
    num_heads: 2
  tokenizer: {}

height: 32
width: 32
num_frames: 9
frozen_dtype: null        # fp32 on the CPU
max_sequence_length: 16
vae_tiling: false
sampling:
  num_inference_steps: 4
  fps: 5                    # the synthetic episodes' frame rate (a random tiny model has no training fps)
val:
  num_videos: 1
  num_inference_steps: 2
train:
  mode: full
  lr: 1.0e-3
  warmup_steps: 1

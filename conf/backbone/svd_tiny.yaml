# Tiny random-initialised SVD (same classes as the real one) so everything runs on a CPU in seconds.
defaults:
  - svd
  - _self_

pretrained: null
tiny:
  seed: 0
  unet:
    sample_size: 8
    in_channels: 8
    out_channels: 4
    down_block_types: [CrossAttnDownBlockSpatioTemporal, DownBlockSpatioTemporal]
    up_block_types: [UpBlockSpatioTemporal, CrossAttnUpBlockSpatioTemporal]
    block_out_channels: [32, 32]
    layers_per_block: 1
    cross_attention_dim: 16
    transformer_layers_per_block: 1
    num_attention_heads: [2, 2]
    addition_time_embed_dim: 4
    projection_class_embeddings_input_dim: 12
    num_frames: 5
  vae:
    in_channels: 3
    out_channels: 3
    down_block_types: [DownEncoderBlock2D, DownEncoderBlock2D]
    block_out_channels: [32, 32]
    layers_per_block: 1
    latent_channels: 4
    sample_size: 16
  image_encoder:
    hidden_size: 16
    intermediate_size: 32
    projection_dim: 16
    num_hidden_layers: 1
    num_attention_heads: 2
    image_size: 32
    patch_size: 8
  text_encoder:             # used with text_conditioning=true
    vocab_size: 514
    hidden_size: 16
    intermediate_size: 32
    projection_dim: 16
    num_hidden_layers: 1
    num_attention_heads: 2
    max_position_embeddings: 16
    bos_token_id: 512        # the tiny tokenizer's <|startoftext|> / <|endoftext|>
    eos_token_id: 513
    pad_token_id: 513
  feature_extractor:
    size: {shortest_edge: 32}
    crop_size: {height: 32, width: 32}

height: 16
width: 16
num_frames: 5
vae_chunk: 16
sampling:
  num_inference_steps: 4
  fps: 5                    # the synthetic episodes' frame rate (a random tiny model has no training fps)
  guidance_scale: 2.0
val:
  num_videos: 1
  num_inference_steps: 2
train:
  lr: 1.0e-3
  warmup_steps: 1
  cond_dropout: 0.1

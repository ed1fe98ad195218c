# CogVideoX-5B image-to-video with the edited, temporally pooled latent in place of the zero-padded image latent.
# pretrained: a local folder in the Hugging Face layout of THUDM/CogVideoX-5b-I2V (or CogVideoX1.5-5B-I2V):
#   transformer/ vae/ text_encoder/ tokenizer/ (scheduler/ is not read: the settings are below).
name: cogvideox
pretrained: ???
tiny: null
seed: 0
# condition: edited        # (default) | first_frame: ablation with the pipeline's own image condition;
#                          #   set it with +backbone.condition=first_frame
height: 480
width: 720
num_frames: 49
max_sequence_length: 226
vae_tiling: true
frozen_dtype: null        # bfloat16 | float16: store the frozen encoders / VAE in half precision
scheduler:            # CogVideoXDPMScheduler / CogVideoXDDIMScheduler (5B-I2V settings)
  beta_schedule: scaled_linear
  beta_start: 0.00085
  beta_end: 0.012
  prediction_type: v_prediction
  rescale_betas_zero_snr: true
  timestep_spacing: trailing
  set_alpha_to_one: true
  clip_sample: false
  snr_shift_scale: 1.0
sampling:
  sampler: dpm              # dpm | ddim
  num_inference_steps: 50
  guidance_scale: 6.0       # text guidance, as the pipeline
  fps: 8
gripper_latent:
  vector_file: null
  bias_scale: 0.5
  open_bias_file: null
  closed_bias_file: null
train:
  mode: lora                # full | lora (temporal is SVD-only)
  lora_rank: 128
  lora_alpha: 128
  lora_targets: [to_q, to_k, to_v, to_out.0]
  lr: 1.0e-4
  betas: [0.9, 0.95]
  weight_decay: 1.0e-4
  warmup_steps: 200
  ema_decay: null
  cond_dropout: 0.1         # empty-prompt dropout, for text classifier-free guidance
  gradient_checkpointing: true
val:
  num_videos: 2
  num_inference_steps: 50

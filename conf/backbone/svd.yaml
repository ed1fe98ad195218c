# Stable Video Diffusion (img2vid) with the edited latent video in place of the repeated first-frame latent.
# pretrained: a local folder in the Hugging Face layout of stabilityai/stable-video-diffusion-img2vid(-xt):
#   unet/ vae/ image_encoder/ feature_extractor/ (scheduler/ is not read: EDM settings are below).
defaults:
  - /schema/backbone/svd@_here_   # md3d.models.config.SVDConfig's keys and types
  - _self_
name: svd
pretrained: ???
tiny: null
seed: 0
condition: edited         # edited (the paper) | first_frame: ablation with the pipeline's own image condition
height: 320
width: 512
num_frames: 14
motion_bucket_id: 127
noise_aug_strength: 0.02
text_conditioning: false  # true: the instruction through CLIP's text tower as a 2nd cross-attention token;
                          #   pretrained then also needs text_encoder/ and tokenizer/ (a CLIP whose
                          #   projection_dim is 1024, e.g. OpenCLIP ViT-H's text tower)
clip_resize: pipeline     # pipeline: the SVD pipeline's _resize_with_antialiasing | bicubic (exports before v2)
vae_chunk: 8              # frames per VAE encode call
frozen_dtype: null        # bfloat16 | float16: store the frozen encoders / VAE (and a LoRA base) in half precision
decode_chunk: null        # frames per temporal-decoder call; null = all frames at once (the pipeline's default)
scheduler:            # EDMEulerScheduler: SVD's v-prediction preconditioning, sigma_data 1
  sigma_min: 0.002
  sigma_max: 700.0
  sigma_data: 1.0
  prediction_type: v_prediction
  sigma_schedule: karras
  rho: 7.0
edm:                  # training noise levels: log sigma ~ N(p_mean, p_std^2)
  p_mean: 0.7
  p_std: 1.6
sampling:
  num_inference_steps: 25
  guidance_scale: 3.0       # per-frame ramp from min_guidance_scale to this, as SVD's pipeline
  min_guidance_scale: 1.0
  fps: null                 # the added_time_ids fps; null = the training clips' fps (episode fps / stride),
                            #   which the export records
gripper_latent:
  vector_file: null         # (C,) .npy; null pools the first frame's gripper circle
  bias_scale: 0.5           # open = +bias_scale, closed = -bias_scale (fixed, no new parameters)
  bias_units: scaled        # scaled: in the VAE's unit-variance latent units (as strong for SVD as for
                            #   CogVideoX) | absolute: added as-is to the unscaled image latent (exports before v2)
  open_bias_file: null
  closed_bias_file: null
object_latent:
  source: keep              # keep (the paper: the first latent under the painted vectors, so the object also
                            #   stays at its start) | erase (variant: start cells filled with the surrounding
                            #   table's mean latent in later frames; docs/results.md measures both)
train:
  mode: temporal            # full | temporal | lora
  lora_rank: 16
  lora_alpha: 16
  lora_targets: [to_q, to_k, to_v, to_out.0]
  lr: 1.0e-5
  betas: [0.9, 0.999]
  weight_decay: 0.01
  eps: 1.0e-8
  warmup_steps: 500
  ema_decay: null
  cond_dropout: 0.1         # drop image latent + CLIP embedding together, for classifier-free guidance
  gradient_checkpointing: true
  region_weight: 1.0        # loss weight of the latent cells the object and gripper cover (1: plain
                            #   diffusion loss, as the paper; > 1 weights the small moving parts up)
  cache_latents: false      # keep the frozen VAE's latent distribution of every training frame in memory
                            #   (keyed by the frame's content): later epochs skip the VAE, same result
  offload_vae_decoder: true  # the VAE decoder waits in CPU memory while training and comes to the GPU
                            #   only while validation videos decode (the encoder stays: every step uses it)
val:
  num_videos: 2
  num_inference_steps: 25

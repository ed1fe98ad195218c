# CogVideoX-5B image-to-video with the edited, temporally pooled latent in place of the zero-padded image latent.
# pretrained: a local folder in the Hugging Face layout of THUDM/CogVideoX-5b-I2V (or CogVideoX1.5-5B-I2V):
#   transformer/ vae/ text_encoder/ tokenizer/ (scheduler/ is not read: the settings are below).
defaults:
  - /schema/backbone/cogvideox@_here_   # md3d.models.config.CogVideoXConfig's keys and types
  - _self_
name: cogvideox
pretrained: ???
tiny: null
seed: 0
condition: edited         # edited (the paper) | first_frame: ablation with the pipeline's own image condition
height: 480
width: 720
num_frames: 49
max_sequence_length: 226
vae_tiling: true
frozen_dtype: bfloat16    # bfloat16 | float16 | null: the frozen T5 / VAE and, in LoRA mode (the default), the
                          #   frozen transformer base in half precision (~11 GB less for 5B); LoRA weights fp32
image_noise:              # I2V fine-tuning's noise on the first frame before encoding, log sigma ~ N(-3, 0.5^2)
  p_mean: -3.0            #   (CogVideoX's recipe); null = none (exports before v2)
  p_std: 0.5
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
  fps: null                 # frame rate of the written video (CogVideoX 1.0 takes no fps); null = the
                            #   training clips' fps, which the export records
gripper_latent:
  vector_file: null
  bias_scale: 0.5
  bias_units: scaled        # scaled (unit-variance latent units) | absolute (exports before v2)
  open_bias_file: null
  closed_bias_file: null
object_latent:
  source: keep              # keep (the paper: the first latent under the painted vectors, so the object also
                            #   stays at its start) | erase (variant: start cells filled with the surrounding
                            #   table's mean latent in later frames; docs/results.md measures both)
train:
  mode: lora                # full | lora (temporal is SVD-only)
  lora_rank: 64             # 49x480x720 LoRA step modelled at 18.7 GiB (20.1 GB) with these defaults; r128: 19.5 GiB,
  lora_alpha: 64            #   r32: 18.3 GiB (benchmarks/memory_model.py; cogvideox-factory's r64: ~20.8 GB)
  lora_targets: [to_q, to_k, to_v, to_out.0]
  lr: 1.0e-4
  betas: [0.9, 0.95]
  weight_decay: 1.0e-4
  eps: 1.0e-8
  warmup_steps: 200
  ema_decay: null
  cond_dropout: 0.1         # empty-prompt dropout, for text classifier-free guidance
  gradient_checkpointing: true
  region_weight: 1.0        # loss weight of the latent cells the object and gripper cover (1: plain
                            #   diffusion loss, as the paper; > 1 weights the small moving parts up)
  cache_latents: false      # keep the frozen VAE's latent distribution of every training frame in memory
                            #   (keyed by the frame's content): later epochs skip the VAE, same result
  cache_text: true          # the T5 embedding of every instruction of the shards, computed once before the
                            #   first step and kept in CPU memory by text: T5-XXL (9.5 GB in bf16) then
                            #   leaves the GPU (about 1.9 MB of CPU memory per distinct instruction)
  offload_vae_decoder: true  # the VAE decoder waits in CPU memory while training and comes to the GPU
                            #   only while validation videos decode (the encoder stays: every step uses it)
val:
  num_videos: 2
  num_inference_steps: 50

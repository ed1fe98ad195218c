# python -m md3d.models.vae_pretrain experiment=demo_svd data_dir=SHARDS out_dir=DIR [vae.steps=N]
# Trains the backbone's VAE as an autoencoder on episode frames and writes all components (diffusers
# layout) to out_dir; train the denoiser on it with backbone.pretrained=out_dir.
defaults:
  - backbone: svd_tiny
  - _self_
  - experiment: null   # e.g. demo_svd / demo_cogvideox: the training architecture and its `vae:` settings
  - override hydra/job_logging: stdout

data_dir: ???
out_dir: ???
max_episodes: null
vae:
  steps: 2000
  batch_size: 4
  clip_frames: 5
  lr: 1.0e-3
  kl_weight: 1.0e-4
  l1_weight: 0.5
  seed: 0
  log_every: 50
  max_minutes: null
  holdout: 0.1
  train_part: all       # all | decoder (keeps the encoder and latent space: trained denoisers stay valid)
  region_weight: 1.0    # reconstruction weight of the object's and gripper's pixels (1: all pixels alike)
  crop: null            # side of random square crops of the frames (a multiple of the VAE's factor; null: whole)
  crop_on_parts: 0.0    # share of the crops centred on an object or gripper pixel

hydra:
  help:                    # --help: the usage line of every md3d command, then Hydra's groups and keys
    app_name: python -m md3d.models.vae_pretrain
    header: |
      usage: python -m md3d.models.vae_pretrain [key=value ...]

      Pre-train or fine-tune a small backbone's VAE as an autoencoder on frames.
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false

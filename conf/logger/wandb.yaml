# Weights & Biases, offline by default (no network needed; `wandb sync run_dir/wandb/...` later).
# WANDB_DIR / WANDB_CACHE_DIR / WANDB_CONFIG_DIR are pointed at the run folder by train.py.
_target_: lightning.pytorch.loggers.WandbLogger
project: md3d
name: ${hydra:job.name}-${hydra:job.num}
save_dir: ${run_dir}
offline: true
log_model: false

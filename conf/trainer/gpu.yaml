# One GPU, bf16 mixed precision.
defaults:
  - cpu
  - _self_
accelerator: gpu
precision: bf16-mixed
max_steps: 30000
limit_val_batches: 4
log_every_n_steps: 25

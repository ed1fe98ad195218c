# Single-process CPU training (tests, smoke runs).
_target_: lightning.Trainer
accelerator: cpu
devices: 1
precision: 32-true
max_steps: 1000
max_epochs: -1
val_check_interval: 1.0
check_val_every_n_epoch: 1
limit_val_batches: 2
num_sanity_val_steps: 0
log_every_n_steps: 10
gradient_clip_val: 1.0
accumulate_grad_batches: 1
enable_progress_bar: true
enable_model_summary: false

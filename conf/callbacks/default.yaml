# Lightning checkpoints (last + every N steps) under run_dir/checkpoints, and the learning-rate monitor.
checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: "step{step:07d}"
  auto_insert_metric_name: false
  every_n_train_steps: 500
  save_top_k: -1
  save_last: true
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step

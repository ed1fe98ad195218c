# Lightning checkpoints (last + every N steps) under run_dir/checkpoints, and the learning-rate monitor.
checkpoint:
  _target_: md3d.models.checkpointing.RunCheckpoint   # ModelCheckpoint; last.ckpt also at the final step
  dirpath: ${run_dir}/checkpoints
  filename: "step{step:07d}"
  auto_insert_metric_name: false
  every_n_train_steps: 500
  save_top_k: -1
  save_last: true
  enable_version_counter: false   # last.ckpt is always the newest: a run resumed with other checkpoint
                                  # settings would otherwise write last-v1.ckpt and a rerun resume the old one
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
progress_bar:            # train: <step>/<trainer.max_steps> across epochs (and on resume), epoch in the label
  _target_: md3d.utils.training_progress.StepProgressBar
final_metrics:           # run_dir/final_metrics.json: the last logged metrics (the sweep summary reads them)
  _target_: md3d.utils.training_progress.FinalMetrics
  dirpath: ${run_dir}

_target_: md3d.models.checkpointing.AppendingCSVLogger   # Lightning CSVLogger that appends on resume
save_dir: ${run_dir}
name: csv
version: ""

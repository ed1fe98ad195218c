# curate.py: a source of episodes -> shuffled train/val WebDataset shards + manifest.json in out_dir.
#   python curate.py source=synthetic num_episodes=1000 seed=0 out_dir=data/synthetic
#   python curate.py source=synthetic num_episodes=5000 workers=8 source.world.image_size=[256,256]
#   python curate.py source=synthetic planner=linear velocity=trapezoid ...   # planner used by the synthetic world
defaults:
  - source: synthetic      # synthetic | bridge_rlds | bridge_raw | bridge_numpy (the Bridge curation issue)
  - planner: astar_chomp   # md3d.planning method for synthetic episodes
  - velocity: sine
  - gripper_radius         # gripper_radius: metres, the synthetic world's and the Bridge labeller's (meta.gripper_radius)
  # Bridge labelling components (conf/curate/, used by the bridge_* sources), e.g. curate/pointmap=depth
  - curate/pointmap: vggt      # vggt | depth | synthetic
  - curate/gripper: yolo       # yolo | color
  - curate/grounding: qwen     # qwen | hint
  - curate/segmenter: sam      # sam | geometric
  - _self_

out_dir: ???               # shard folder (train-%06d.tar, val-%06d.tar, manifest.json)
num_episodes: 100          # episodes to make (synthetic) or to read at most (readers)
seed: 0                    # fixes every episode and the shard shuffle
val_fraction: 0.1          # evenly spread share of episodes written to the val split
workers: 1                 # processes producing episodes (same shards for any count)
progress: true
shards:
  max_count: 1000          # episodes per shard at most
  max_bytes: 268435456     # bytes per shard at most (256 MB)
  shuffle_buffer: 4096     # encoded episodes held for the seeded shuffle before writing
stages: []                 # labelling stages (_target_ configs, Episode -> Episode | None), in order
dry_run: false             # list the source's episodes (id, steps, instruction, grasp/release) and stop
slice: null                # curate only slice i of num_slices into out_dir/slices/ (resumable; -m + submitit)
num_slices: 1
merge: false               # write out_dir/manifest.json over all finished slices
merge_partial: false       # merge even if some slices are missing
overwrite: false           # replace an existing md3d shard set in out_dir (written beside it, swapped at the end)

hydra:
  help:                    # --help: the usage line of every md3d command, then Hydra's groups and keys
    app_name: python curate.py
    header: |
      usage: python curate.py [key=value ...]

      Curate a source's episodes into WebDataset shards (e.g. source=synthetic out_dir=DIR).
  run:
    dir: outputs/curate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false

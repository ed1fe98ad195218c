# python evaluate.py generated=DIR reference=SHARDS [out_dir=DIR] [tracker=cotracker tracker.checkpoint=F]
# generated: a folder (<key>.mp4, <key>/video.mp4 from `sample.py batch=...`, or episode shards), a list of
# folders, or {method_name: folder, ...}; one results row per method.
defaults:
  - evaluate_schema         # md3d.eval.config.EvaluateConfig's keys and types
  - tracker: color
  - override hydra/job_logging: stdout   # log to the console, leave no evaluate.log in the working dir
  - _self_

generated: ???
reference: ???              # reference episode shards (folder or pattern), matched by episode key
split: null                # the held-out episodes only: a split name (val: the manifest's val split) or a list
                           #   of episode keys [key1,key2]; null = every episode of the shards (training ones too)
generated_format: auto      # auto | videos | shards
against: reference          # reference: the reference episode's 3D tracks (paper); plan: the conditioning plan
include_reference: true     # add the reference videos as a row: the tracker's error floor
max_episodes: null
psnr_cap_db: 100.0          # identical frames have infinite PSNR; each frame is capped here
progress: true
fvd:
  i3d: null                 # path to an I3D TorchScript (i3d_torchscript.pt); null: FVD skipped
  required: false           # true: a missing file is an error instead of a skip
  device: cpu
  batch_size: 4
out_dir: outputs/eval/${now:%Y-%m-%d_%H-%M-%S}
overwrite: false            # replace an earlier md3d evaluation in out_dir (never a folder with other files)
allow_partial: false        # read a reference shard folder whose manifest is missing or disagrees with its shards
min_frames: 2               # a generated video with fewer frames is refused (reported as incomplete, not scored)

hydra:
  help:                    # --help: the usage line of every md3d command, then Hydra's groups and keys
    app_name: python evaluate.py
    header: |
      usage: python evaluate.py [key=value ...]

      Evaluate generated videos against reference episodes: PSNR, SSIM, FVD, TrajError.
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false

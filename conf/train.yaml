# train.py: fit a backbone on curated shards with Lightning, then export it in diffusers format.
#   python train.py experiment=smoke_svd                # tiny SVD on synthetic shards, CPU, minutes
#   python train.py experiment=bridge_cogvideox backbone.pretrained=/models/CogVideoX-5b-I2V trainer=ddp
#   python train.py ckpt_path=outputs/train/RUN/checkpoints/last.ckpt ...   # resume
#   python train.py -m backbone.train.lr=1e-4,3e-4 backbone.gripper_latent.bias_scale=0.25,0.5   # sweep
#   python train.py -m hydra/launcher=slurm experiment=bridge_svd            # on SLURM (submitit)
defaults:
  - backbone: svd_tiny       # svd | cogvideox (pretrained dirs) | svd_tiny | cogvideox_tiny
  - data: synthetic          # synthetic | bridge (the DataModule, md3d.data.loading.datamodule)
  - optional planner: astar_chomp   # the planner group (synthetic episodes are planned with it)
  - trainer: cpu             # cpu | gpu | ddp | fsdp | deepspeed
  - logger: wandb            # wandb (offline) | csv | none
  - callbacks: default
  - experiment: null        # experiment=NAME (conf/experiment/); an unknown name is an error
  - _self_

seed: 0
run_dir: ${hydra:runtime.output_dir}   # every output of the job (checkpoints, logs, videos, export)
ckpt_path: null            # a Lightning checkpoint to resume from, or "last"
init_from: null            # an md3d export folder (train.py's export/) to start from
export: true               # write run_dir/export (diffusers save_pretrained layout + md3d.json) at the end

hydra:
  help:                    # --help: the usage line of every md3d command, then Hydra's groups and keys
    app_name: python train.py
    header: |
      usage: python train.py [key=value ...]

      Train a trajectory-conditioned video backbone (e.g. experiment=smoke_svd).
  run:   # a new folder per run; resuming (ckpt_path=R/checkpoints/X.ckpt) continues in R itself
    dir: ${md3d_resume_dir:${ckpt_path},'outputs/train/${now:%Y-%m-%d_%H-%M-%S}'}
  sweep:
    dir: multirun/train/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  callbacks:
    sweep_summary:         # multirun: <sweep dir>/summary.csv + a printed table of final metrics per point
      _target_: md3d.utils.sweep.SweepSummary
  job:
    chdir: false

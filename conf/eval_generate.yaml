# python -m md3d.eval.generate ckpt=EXPORT reference=SHARDS out_dir=DIR [trajectory=replan planner=linear]
# One video per held-out reference episode, in sample.py's job-folder layout (DIR/<key>/video.mp4 +
# plan.npz + job.json), for `python evaluate.py generated=DIR reference=SHARDS`.
defaults:
  - planner: null          # with trajectory=replan: astar_chomp | astar | linear
  - velocity: null
  - override hydra/job_logging: stdout
  - _self_

ckpt: ???                  # a train.py export folder (md3d.json + diffusers layout)
backbone: null             # optional overrides of the export's config (e.g. {sampling: {...}})
reference: ???             # reference episode shards
split: null                # the held-out episodes only: a split name (val: the manifest's val split) or a list
                           #   of episode keys [key1,key2]; null = every episode of the shards (training ones too)
out_dir: ???
trajectory: reference      # reference: the episode's own tracks; replan: planned again in its scene;
                           # other_object: planned to pick another object of the scene (same first frame)
mode: model                # model: generate; condition: write the VAE-decoded edited latent (a diagnostic);
                           #   vae: the reference video through the model's VAE (a perfect denoiser's output);
                           #   static: the first frame repeated (the no-motion level)
seed: 0
num_inference_steps: null  # null = the export's backbone.sampling
guidance_scale: null
max_episodes: null
threads: null              # torch threads (1 is fastest on a busy shared CPU)
progress: true

hydra:
  help:                    # --help: the usage line of every md3d command, then Hydra's groups and keys
    app_name: python -m md3d.eval.generate
    header: |
      usage: python -m md3d.eval.generate [key=value ...]

      Generate videos of held-out reference episodes for evaluate.py.
  run:
    dir: .
  output_subdir: null
  job:
    chdir: false

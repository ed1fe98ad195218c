# sample.py: image + instruction + clicks -> 3D occupancy -> 3-stage plan -> edited latent -> video.
# No arguments: the built-in demo scene (md3d.data.synthetic.world.demo_scene, exact depth) end to end.
#   python sample.py image=IMG prompt="put the carrot on the plate" object=[u,v] target=[u,v] gripper=[u,v] \
#     scene=depth scene.depth=D scene.intrinsics=[fx,fy,cx,cy] [grasp=[u,v]] [backbone=svd backbone.pretrained=DIR]
#   python sample.py batch=jobs.jsonl out_dir=DIR
#   python sample.py -m hydra/launcher=slurm_sample batch=jobs.jsonl out_dir=DIR 'slice=range(0,64)' num_slices=64
#   python sample.py batch=jobs.jsonl out_dir=DIR merge=true
# The perception keys (image, clicks, grid, scene/, segmenter/) come from perception.yaml, unchanged.
defaults:
  - perception               # image, object, target, gripper, gripper_xyz, grasp, box, grid; scene/ segmenter/
  - sample_schema            # md3d.pipeline.config.SampleConfig's keys and types (extends perception's)
  - gripper_radius           # gripper_radius: the gripper sphere's radius in metres (as in the training data)
  - planner: astar_chomp     # astar_chomp (the paper) | astar | linear
  - velocity: sine           # sine (the paper) | trapezoid | minjerk | constant
  - backbone: demo           # demo (tiny SVD, 14 frames) | svd_tiny | cogvideox_tiny | svd | cogvideox (pretrained dirs)
  - override scene: synthetic  # with no image: the demo scene; with image=..., pick scene=depth | vggt | depth_model
  - _self_

image: null              # RGB image file; null = the built-in demo scene with its own clicks and instruction
prompt: null             # the instruction, e.g. "put the carrot on the plate" (null only for the demo)
object: null             # [u, v] click on the object   (keypoint control)
target: null             # [u, v] click where it goes     (keypoint control)
grasp: null              # [u, v] where on the object the gripper closes (affordance control)
grounding: words         # object / target without a click, found from the instruction: words (colour and shape
                         #   words matched to the segmented objects, no weights) | qwen (Qwen-VL, grounding_model=DIR) | none
grounding_model: null    # grounding=qwen: a local Qwen2-VL / Qwen2.5-VL folder
trajectory: null         # FILE: full-trajectory control; (N, 3) camera points or (N, 2) pixels (.npy/.npz/.json/.csv);
                         #   planning is skipped and the path is used unchanged (a plan.npz of a run works too)
batch: null              # FILE: jobs.jsonl, one JSON job per line (docs/sampling.md); resumable, writes shards
slice: null              # with batch: run only jobs slice, slice+num_slices, ... into out_dir/slices/ (-m + SLURM)
num_slices: 1
merge: false             # write out_dir/manifest.json over all finished slices (after the slice jobs)
merge_partial: false     # merge even if some slices are missing

ckpt: null               # trained weights: a folder exported by train.py (md3d.json + diffusers layout)
demo_ckpt: assets/demo_svd  # the committed demo model (scripts/train_demo_models.sh exports runs/demo/svd_edited/export; relative
                         #   to the current folder); the built-in demo uses it when it exists, else the random tiny SVD
num_frames: null         # null = the backbone's num_frames (or the trajectory file's length)
num_inference_steps: null  # null = backbone.sampling.num_inference_steps
guidance_scale: null     # null = backbone.sampling.guidance_scale
frame_fit: crop          # an image of another aspect ratio than the model's frame: crop (centred, slid to keep the
                         #   object and tracks) | pad (edges repeated) | stretch; K follows, plan.json records it
nominal_depth: 0.75      # up-to-scale scenes (scene=vggt): the radius is scaled by median depth / nominal_depth
fps: null                # frame rate of the written videos; null = backbone.sampling.fps (else 8)
seed: 0
device: auto             # auto (cuda if present, else cpu) | cpu | cuda | cuda:N
dtype: auto              # auto (bf16 on CUDA, float32 on CPU) | float32 | bf16 | fp16
cpu_offload: false       # keep weights on the CPU and move each part to the GPU only while it runs

out_dir: null             # null: outputs/sample/<date>_<time> (a run), outputs/batch/<jobs file name> (a batch,
                         #   so rerunning the same command resumes it)
overwrite: false         # replace an earlier md3d sample output in out_dir (never a folder with other files)

hydra:
  help:
    app_name: python sample.py
    header: |
      usage: python sample.py [key=value ...]

      sample.py: image + instruction + clicks -> 3D occupancy -> planned 3D trajectory -> generated video.
        python sample.py                                   the built-in demo scene
        python sample.py image=IMG prompt="put the carrot on the plate" object=[u,v] target=[u,v] \
            gripper=[u,v] scene=depth scene.depth=D scene.intrinsics=[fx,fy,cx,cy] [grasp=[u,v]]
        python sample.py ... trajectory=FILE               full-trajectory control (planning skipped)
        python sample.py batch=jobs.jsonl out_dir=DIR      batch synthesis (resumable, writes shards)
        python sample.py -m hydra/launcher=slurm_sample batch=jobs.jsonl out_dir=DIR 'slice=range(0,64)' num_slices=64
        python sample.py batch=jobs.jsonl out_dir=DIR merge=true     one shard set over the slices
        python sample.py ckpt=EXPORT ...                   a train.py export (its md3d.json sets backbone and frames)
      The output folder is printed last; docs/sampling.md explains the outputs.
    footer: |
      Powered by Hydra (https://hydra.cc). Any key below can be overridden as key=value.

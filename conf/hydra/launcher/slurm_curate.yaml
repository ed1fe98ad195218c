# One SLURM job per curation slice (hydra-submitit-launcher), then merge:
#   python curate.py -m hydra/launcher=slurm_curate source=bridge_raw source.path=... out_dir=DIR \
#       'slice=range(0,64)' num_slices=64 curate/pointmap=vggt curate.pointmap.checkpoint_dir=...
#   python curate.py out_dir=DIR merge=true
# A finished slice is skipped on rerun, so resubmitting the same sweep redoes only failed slices.
defaults:
  - submitit_slurm

timeout_min: 720
nodes: 1
tasks_per_node: 1
gpus_per_node: 1        # VGGT, SAM and Qwen-VL run on the GPU (device=cuda in conf/curate/*)
cpus_per_task: 8
mem_gb: 64
partition: null
account: null
qos: null
constraint: null
max_num_timeout: 2
additional_parameters: {}
array_parallelism: 64

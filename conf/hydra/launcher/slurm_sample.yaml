# One SLURM job (one GPU) per batch-synthesis slice (hydra-submitit-launcher), then merge:
#   python sample.py -m hydra/launcher=slurm_sample batch=jobs.jsonl out_dir=DIR 'slice=range(0,64)' num_slices=64 \
#       backbone=svd ckpt=EXPORT
#   python sample.py batch=jobs.jsonl out_dir=DIR merge=true
# Finished jobs are skipped on rerun, so resubmitting the same sweep redoes only what is missing.
defaults:
  - submitit_slurm

timeout_min: 720
nodes: 1
tasks_per_node: 1
gpus_per_node: 1        # the backbone's sampling loop runs on the GPU (device=auto picks it)
cpus_per_task: 8
mem_gb: 64
partition: null
account: null
qos: null
constraint: null
max_num_timeout: 2
additional_parameters: {}
array_parallelism: 64

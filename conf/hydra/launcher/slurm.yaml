# SLURM through hydra-submitit-launcher: `python train.py -m hydra/launcher=slurm ...`, one job per sweep point.
defaults:
  - submitit_slurm

timeout_min: 2880
nodes: 1
gpus_per_node: 8
tasks_per_node: 8          # one task per GPU: Lightning picks up SLURM's ranks
cpus_per_task: 8
mem_gb: 480
partition: null
account: null
qos: null
constraint: null
signal_delay_s: 120        # Lightning saves and requeues on SIGUSR1
max_num_timeout: 3
additional_parameters: {}
array_parallelism: 16

# Slurm through submitit: pebs-eval -m hydra/launcher=slurm evader=static,greedy,rash
defaults:
  - submitit_slurm

timeout_min: 120            # wall-clock limit per job (minutes)
cpus_per_task: 4            # CPU cores per job
mem_gb: 16                  # memory per job (GB)
gpus_per_node: 0            # GPUs per job (no preset sets it: pass hydra.launcher.gpus_per_node=1 for GPU trainings)
tasks_per_node: 1           # one process per job
nodes: 1                    # one node per job
partition: null             # your cluster's partition

# Sweeps on a Slurm cluster through submitit (pip install -e ".[launchers]"):
#   python -m safedrive.train -m hydra/launcher=slurm hydra.launcher.partition=<partition> \
#       variant=baseline,soft,hard seed=1,2,3,4,5
# Each job is one array task. Its torch and EnvPool threads are capped at cpus_per_task.
defaults:
  - submitit_slurm

partition: null         # sbatch --partition; null: the cluster's default
account: null           # sbatch --account
qos: null               # sbatch --qos
cpus_per_task: 2        # CPUs per job (EnvPool's threads, then torch's)
mem_gb: 8               # memory per job
gpus_per_node: 0        # the networks are small: CPU training is faster than a GPU's launch overhead
timeout_min: 30         # a 35k-frame run on EnvPool takes about a minute
array_parallelism: 64   # array tasks running at once
# A job that hits its time limit is requeued this many times; the requeued job finds its checkpoint in
# its own directory and resumes from it.
max_num_timeout: 3

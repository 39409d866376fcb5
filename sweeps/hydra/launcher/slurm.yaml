# Slurm via hydra-submitit-launcher: one array job per launch, one run (one GPU) per array task.
#   python -m sweeps.launch paper_grid hydra/launcher=slurm hydra.launcher.partition=<partition>
# Every field of hydra-submitit-launcher's submitit_slurm can be overridden the same way
# (hydra.launcher.account=..., hydra.launcher.qos=..., hydra.launcher.constraint=...).
defaults:
  - submitit_slurm

partition: null            # REQUIRED on most clusters: hydra.launcher.partition=<name>
gpus_per_node: 1           # one run per GPU
tasks_per_node: 1
cpus_per_task: 8           # rendering (EGL) + data loading
mem_gb: 64                 # the replay of 100k frames lives on the GPU by default; host RAM for the rest
timeout_min: 1440          # per array task; a 500k pixel run takes several GPU-hours
array_parallelism: 32      # at most this many runs at once
# On the time limit submitit requeues the task (up to max_num_timeout times); the run resumes
# from its last checkpoint. Re-launching the sweep afterwards completes whatever is left.
max_num_timeout: 3
signal_delay_s: 120
setup: []                  # shell lines run before the job, e.g. ["source .venv/bin/activate"]

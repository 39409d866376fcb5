# Shared by every sweep config in sweeps/ (a sweep = a list of ccfdm.train runs).
# Launch: python -m sweeps.launch <sweep> [--tasks ..] [--methods ..] [--seeds ..] [--budget ..]
#         [hydra/launcher=joblib hydra.launcher.n_jobs=2 | hydra/launcher=slurm hydra.launcher.partition=gpu]
defaults:
  - override hydra/job_logging: none
  - override hydra/hydra_logging: none
  - _self_

sweep:
  name: ???
  tasks: ${paper_tasks:}   # the protocol's six tasks (ccfdm/harness/benchmark.py), Table 1 order
  methods: [ccfdm]         # method labels: <agent> or <agent>+<ablation> (an entry of `ablations` below)
  seeds: [1, 2, 3, 4, 5]
  budget: 500000           # env steps; the eval grid (every 10k) also hits 100k, so one run gives both rows
  overrides: []            # extra ccfdm.train overrides for every run, e.g. [device=cuda:0]
  runs_root: results/runs  # runs land in <runs_root>/<task>/<method>/<budget>/seed<k>

# Ablation label -> the agent overrides it stands for: the one table, ccfdm/config/ablations.yaml. A run of
# method <agent>+<label> gets these overrides plus the top-level `ablation=<label>`; labels compose with "+".
ablations: ${ablation_table:}

# Set by `python -m sweeps.launch` for each job: the plan file it wrote and the job's cell in it.
plan_file: null
cell: null

hydra:
  job:
    name: ${sweep.name}
    chdir: false
  run:
    dir: .
  sweep:
    dir: results/sweeps/${sweep.name}/${now:%Y%m%d-%H%M%S}   # git-ignored scratch (.gitignore written there)
    subdir: ${hydra.job.num}

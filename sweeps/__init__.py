"""Sweeps, reproduction and tuning: the command-line tools that run many ccfdm.train runs.

    python -m sweeps.launch <sweep> ...   a Hydra multirun of ccfdm.train runs (sweeps/*.yaml), resumable
    python -m sweeps.tune ...             Optuna study over CCFDM's C and gamma, with pruning

Modules: compose (a cell's config), selection (a command line's lists, seeds, budgets), locks (one process per run
dir), existing_runs (the runs already there), grid (sweep specs -> cells -> plan), launch (CLI), job (the Hydra
task run per cell), tune (Optuna). `sweeps.operations` holds how runs get machines and land in results/: the CPU
campaign, GPU windows, the offline bundle and wheelhouse, the record import.
"""

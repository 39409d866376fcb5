"""Sweeps, reproduction, tuning and the campaigns: the command-line tools that run many ccfdm.train runs.

    python -m sweeps.launch <sweep> ...   a Hydra multirun of ccfdm.train runs (sweeps/*.yaml), resumable
    python -m sweeps.tune ...             Optuna study over CCFDM's C and gamma, with pruning
    python -m sweeps.campaign ...         the background CPU campaign (a queue of runs in a store)
    python -m sweeps.gpu_window ...       one GPU window: preflight, bench, runs until a deadline, records packed
    python -m sweeps.import_records ...   a window's records into results/runs

Modules: common (locks, parsing, run scan), grid (sweep specs -> cells -> plan), launch (CLI),
job (the Hydra task run per cell), tune (Optuna), campaign, gpu_window, import_records, device_bundle and
wheelhouse (offline installs).
"""

"""One sweep job (a Hydra multirun task): run cell `cell` of the plan file written by
`python -m sweeps.launch`. Not meant to be called by hand; the launcher builds the command:

    python -m sweeps.job --config-name <sweep> -m plan_file=<plan.json> 'cell=range(0,<n>)' \
        hydra.sweep.dir=results/sweeps/<sweep>/<time> [hydra/launcher=joblib|slurm ...]

Each job takes an exclusive lock on its run dir (a second launch skips a run that is running),
then calls ccfdm.train.run: a finished run is left as it is, an interrupted one resumes exactly.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from ccfdm.harness.loop import RunFailed, run
from sweeps.compose import compose_run
from sweeps.existing_runs import read_run
from sweeps.locks import run_lock


def run_cell(plan_file: str, index: int) -> str:

    with open(plan_file) as f:
        plan = json.load(f)
    cells = plan["cells"]
    cell, n = cells[index], len(cells)
    print(f"[sweep] {index + 1} of {n} started: {cell['method']} {cell['task']} seed {cell['seed']}: "
          f"{cell['run_dir']}", flush=True)
    with run_lock(cell["run_dir"]) as got:
        if not got:
            print(f"[sweep] {index + 1} of {n} skipped, another process is running {cell['run_dir']}", flush=True)
            ignore_time_limit_signal()
            return "locked"
        try:
            record = run(compose_run(with_wandb_group(cell["overrides"], plan["sweep"])))
            status = str(record.meta.get("status"))
        except (ValueError, RunFailed) as err:  # recorded in meta.json; the other jobs go on
            print(f"[sweep] {cell['run_dir']}: error: {err}", file=sys.stderr, flush=True)
            status = "failed"
    ignore_time_limit_signal()
    done = sum((read_run(Path(c["run_dir"])) or _NONE).status == "finished" for c in cells)
    print(f"[sweep] {index + 1} of {n} {status}: {cell['run_dir']} ({done} of {n} finished)", flush=True)
    return status


def with_wandb_group(overrides: list[str], sweep: str) -> list[str]:
    """The cell's overrides, with the sweep's name as its W&B group (for `logger.wandb`) unless they set one."""
    if any(o.lstrip("+").startswith("logger.wandb_group=") for o in overrides):
        return list(overrides)
    return [*overrides, f"logger.wandb_group={sweep}"]


def ignore_time_limit_signal() -> None:
    """Under Slurm, once this job's run is done there is nothing left to checkpoint. submitit's handler for the
    time-limit signal (SIGUSR2, `signal_delay_s` before the limit) would still requeue the job if the signal
    came while the process returns its result or exits, and that start can end FAILED although the run
    finished. From here on the signal is ignored, so the job ends COMPLETED."""
    if "SLURM_JOB_ID" in os.environ:
        signal.signal(signal.SIGUSR2, signal.SIG_IGN)


class _NONE:
    status = None


@hydra.main(config_path=".", config_name="paper_grid", version_base="1.3")
def main(cfg: DictConfig) -> str:
    if cfg.plan_file is None or cfg.cell is None:
        raise SystemExit("sweeps.job runs cells of a plan: use `python -m sweeps.launch <sweep>`")
    return run_cell(str(cfg.plan_file), int(cfg.cell))


if __name__ == "__main__":
    main()

"""The run directories a sweep finds already there, read only: each one's meta.json and evaluation steps; and the
scratch folder of Hydra's job folders, ignored by git."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ccfdm.harness.run_record import META_NAME, EvalFormatError, eval_returns, find_runs, read_meta


@dataclass
class ExistingRun:
    path: Path
    meta: dict
    eval_steps: list[int]

    @property
    def status(self) -> str:
        return self.meta.get("status", "?")


def read_run(run_dir: Path) -> ExistingRun | None:
    """A run's meta.json and evaluation steps; None where it has no readable meta.json. A corrupt eval.csv
    counts as no evaluation (the trainer refuses to resume it, naming the file)."""
    try:
        meta = read_meta(Path(run_dir) / META_NAME)
    except (OSError, ValueError):
        return None
    try:
        steps = sorted(eval_returns(run_dir))
    except EvalFormatError:
        steps = []
    return ExistingRun(Path(run_dir), meta, steps)


def scan_runs(root: Path) -> list[ExistingRun]:
    return [run for run in map(read_run, find_runs(root)) if run is not None]


def ignore_dir(path: Path) -> None:
    """Make `path` (e.g. results/sweeps) ignore itself for git: Hydra's job folders are scratch."""
    path.mkdir(parents=True, exist_ok=True)
    gi = path / ".gitignore"
    if not gi.exists():
        gi.write_text("# Hydra multirun folders (job configs, submitit logs): scratch, not results\n*\n")

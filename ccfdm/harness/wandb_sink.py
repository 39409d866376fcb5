"""Weights & Biases beside a run's CSV records (`logger.wandb=true`; the project's `wandb` extra): the scalars
that TensorBoard shows (`ccfdm.harness.tensorboard_sink`: the same tags, from the same rows, live), the composed
config as the W&B config, and env steps as every metric's x axis (`env_step`).

Like the events, the W&B run is a view of the CSVs. `<run_dir>/wandb/` holds wandb's own files (`offline-run-*`)
and `ccfdm-run.json`: the W&B run id and, per record (train.csv, eval.csv), the last env step logged. A resumed run
continues the same W&B run (`resume="allow"` with that id) and logs only the rows past those steps: a resume
truncates the CSVs to the checkpoint and recomputes the rows after it, which W&B already has, so none is logged
twice. Rows that a run wrote before W&B was switched on are logged from its CSVs when W&B opens.

The mode is `WANDB_MODE`'s, `offline` when it is unset: nothing leaves the machine until `wandb sync
<run_dir>/wandb/offline-run-*` (or WANDB_MODE=online). The run's name is its label `<task>/<method>/<budget>/seed<k>`
(a study's trial adds `/trial<n>`); its group is `logger.wandb_group` (a sweep sets its name), else the study's name
for a trial of `sweeps.tune`, else the table's cell `<task>/<method>/<budget>`; its tags are the cell's task, method
and budget. wandb is imported only when a run asks for it.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
import uuid
from pathlib import Path

from ccfdm.harness.benchmark import budget_label
from ccfdm.harness.hydra_config import method_label
from ccfdm.harness.run_record import EVAL_NAME, TRAIN_NAME, atomic_write_text, read_rows
from ccfdm.harness.tensorboard_sink import eval_scalars, train_scalars

WANDB_DIR = "wandb"  # <run_dir>/wandb/: wandb's files and STATE_NAME
STATE_NAME = "ccfdm-run.json"  # {"id": <W&B run id>, "logged": {"train.csv": <env step>, "eval.csv": <env step>}}
INSTALL = "pip install -e '.[wandb]'"
DEFAULT_MODE = "offline"
MODES = ("offline", "online", "disabled", "shared")  # WANDB_MODE values wandb.init takes


def available() -> bool:
    return importlib.util.find_spec("wandb") is not None


def mode() -> str:
    return os.environ.get("WANDB_MODE", "").strip() or DEFAULT_MODE


def wanted(config) -> bool:
    return bool((config.get("logger") or {}).get("wandb", False))


def validate(cfg) -> None:
    """`logger.wandb=true` needs the package and a mode wandb knows; ValueError naming the field otherwise."""
    if not wanted(cfg):
        return
    if not available():
        raise ValueError(f"logger.wandb: the wandb package is not installed; install the project's wandb extra: "
                         f"{INSTALL}")
    if mode() not in MODES:
        raise ValueError(f"logger.wandb: WANDB_MODE={mode()!r} is not one of {', '.join(MODES)}")


def identity(config: dict) -> dict:
    """The W&B run's name, group and tags, from the run's label and table cell."""
    method = method_label(config["agent"]["name"], config.get("ablation"),
                          (config.get("compute") or {}).get("precision", "fp32"))
    budget = budget_label(int(config["env_steps"]))
    cell = f"{config['task']}/{method}/{budget}"
    study = config.get("optuna") or {}
    name = f"{cell}/seed{config['seed']}" + (f"/trial{study['trial']}" if study.get("trial") is not None else "")
    group = (config.get("logger") or {}).get("wandb_group") or study.get("study") or cell
    return {"name": name, "group": str(group), "tags": [str(config["task"]), method, budget]}


def _say(note: str) -> None:
    print(note, file=sys.stderr)


class WandbSink:
    """The W&B run of one run directory: CSV rows in, their scalars out, each env step once per record."""

    def __init__(self, run_dir: Path, config: dict, say=_say):
        import wandb

        self.dir = Path(run_dir) / WANDB_DIR
        self.dir.mkdir(parents=True, exist_ok=True)
        self.state_path = self.dir / STATE_NAME
        state = json.loads(self.state_path.read_text()) if self.state_path.is_file() else {}
        self.run_id = state.get("id") or uuid.uuid4().hex[:12]
        self.logged = {TRAIN_NAME: -1, EVAL_NAME: -1} | state.get("logged", {})
        self._save()  # the id first: a run killed in wandb.init continues the same W&B run
        who = identity(config)
        self.run = wandb.init(project=str((config.get("logger") or {}).get("wandb_project") or "ccfdm"),
                              id=self.run_id, resume="allow", dir=str(run_dir), mode=mode(), config=config,
                              reinit="create_new", settings=wandb.Settings(console="off", silent=True), **who)
        self.run.define_metric("env_step")
        self.run.define_metric("*", step_metric="env_step")
        for name in (TRAIN_NAME, EVAL_NAME):  # rows the CSVs hold that W&B has not had
            for row in read_rows(Path(run_dir) / name):
                self._log(name, row)
        where = (f"; upload it with `wandb sync {self.dir}/offline-run-*`" if mode() == "offline" else "")
        say(f"W&B ({mode()}): run {who['name']} (id {self.run_id}, group {who['group']}) in {self.dir}{where}")

    def _save(self) -> None:
        atomic_write_text(self.state_path, json.dumps({"id": self.run_id, "logged": self.logged}) + "\n")

    def _log(self, record: str, row: dict) -> None:
        step = int(float(row["env_step"]))
        if self.run is None or step <= self.logged[record]:
            return
        scalars = train_scalars(row) if record == TRAIN_NAME else eval_scalars(row)
        self.run.log({**scalars, "env_step": step})
        self.logged[record] = step
        self._save()

    def train_row(self, row: dict) -> None:
        self._log(TRAIN_NAME, row)

    def eval_row(self, row: dict) -> None:
        self._log(EVAL_NAME, row)

    def flush(self) -> None:
        """Nothing to do: wandb writes (and, online, sends) every row as it comes."""

    def close(self) -> None:
        if self.run is not None:
            # Closed while an exception is handled (the loop closes its views when a run stops): a non-zero exit
            # code, so W&B shows the run as stopped until the resume continues it.
            self.run.finish(exit_code=0 if sys.exc_info()[0] is None else 1)
            self.run = None


class Views:
    """The run's views fed the same rows: its TensorBoard board and its W&B run."""

    def __init__(self, *views):
        self.views = views

    def train_row(self, row: dict) -> None:
        for view in self.views:
            view.train_row(row)

    def eval_row(self, row: dict) -> None:
        for view in self.views:
            view.eval_row(row)

    def flush(self) -> None:
        for view in self.views:
            view.flush()

    def close(self) -> None:
        for view in self.views:
            view.close()


def beside(board, run_dir: Path, config: dict, say=_say):
    """The run's board, with its W&B run beside it when the config asks for one (`logger.wandb`)."""
    if not wanted(config):
        return board
    return Views(board, WandbSink(run_dir, config, say))

"""TensorBoard events beside a run's CSV records: scalars of every train.csv and eval.csv row, and the config as
hyperparameters (TensorBoard's HParams plugin) with the final evaluation as the metric.

The CSV files stay the source of truth; the events are a view of them, in `<run_dir>/tensorboard/` (git-ignored).
A resumed run's events are rebuilt from its CSVs (which a resume truncates to the checkpoint) before training goes
on, so no step is written twice; a finished or committed run gets the same events from its CSVs alone
(`python -m ccfdm.board events`, `make board-events`). Without the `tensorboard` package (the
project's `tensorboard` extra) nothing is written, and the trainer says so once.

Tags, with env steps as the step: `eval/<column>`; `curiosity/<metric>` (FDM error, intrinsic reward);
`contrastive/<metric>` (InfoNCE terms); `train/<metric>` (losses, temperature, entropy, Q, steps/s, returns).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from ccfdm.harness.run_record import EVAL_NAME, TRAIN_NAME, read_rows

BOARD_DIR = "tensorboard"  # <run_dir>/tensorboard/: the events of one run
METRIC_TAG = "eval/mean_return"  # the HParams view's metric: its last value is the final evaluation
EVAL_SCALARS = ("mean_return", "std_return")
CURIOSITY = ("fdm_error", "intrinsic_reward")
CONTRASTIVE = ("aux_loss", "curl_infonce", "fdm_infonce")
NOT_SCALARS = ("env_step", "agent_step", "update", "episode")  # the step itself and counters, not measurements


def available() -> bool:
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def train_tag(name: str) -> str:
    group = "curiosity" if name in CURIOSITY else "contrastive" if name in CONTRASTIVE else "train"
    return f"{group}/{name}"


def hparams_of(config: dict) -> dict[str, float | int | str | bool]:
    """The config as HParams values: the run's identity (task, agent, method, seed, budget) and every agent
    setting (`agent.<field>`), lists as strings. Two runs' dicts differ exactly where their configs do."""
    out: dict[str, float | int | str | bool] = {}
    for key in ("task", "seed", "env_steps", "action_repeat", "ablation"):
        if key in config:
            out[key] = _value(config[key])
    for key, value in sorted((config.get("agent") or {}).items()):
        if not key.startswith("_"):
            out[f"agent.{key}"] = _value(value)
    return out


def _value(v):
    if isinstance(v, (bool, int, float, str)):
        return v
    return "none" if v is None else str(v)


def _number(text) -> float | None:
    """A CSV cell as a float (NaN and inf kept: TensorBoard shows them); None for an empty or text cell."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def train_scalars(row: dict) -> dict[str, float]:
    """A train.csv row as the scalars every view shows (TensorBoard, W&B): tag -> value, the counters left out."""
    return {train_tag(name): x for name, value in row.items()
            if name not in NOT_SCALARS and (x := _number(value)) is not None}


def eval_scalars(row: dict) -> dict[str, float]:
    """An eval.csv row as the scalars every view shows: eval/mean_return, eval/std_return."""
    return {f"eval/{name}": x for name in EVAL_SCALARS if (x := _number(row.get(name))) is not None}


class Board:
    """The events writer of one run; every method is a no-op when TensorBoard is off or not installed."""

    def __init__(self, run_dir: Path, config: dict, enabled: bool = True, say=print):
        self.dir = Path(run_dir) / BOARD_DIR
        self.config = config
        self.writer = None
        if not enabled:
            return
        if not available():
            say("note: the tensorboard package is not installed: no TensorBoard events are written "
                "(pip install -e .[tensorboard]; the CSV records are complete without it)")
            return
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(log_dir=str(self.dir))

    @property
    def on(self) -> bool:
        return self.writer is not None

    def train_row(self, row: dict) -> None:
        self._add_scalars(row, train_scalars)

    def eval_row(self, row: dict) -> None:
        self._add_scalars(row, eval_scalars)

    def _add_scalars(self, row: dict, scalars) -> None:
        """The scalars `scalars(row)` names, at the row's env step."""
        if self.writer is None:
            return
        step = int(float(row["env_step"]))
        for tag, x in scalars(row).items():
            self.writer.add_scalar(tag, x, step)

    def hparams(self) -> None:
        """The config as the HParams plugin's session, in this run's own events (not a sub-run)."""
        if self.writer is None:
            return
        from torch.utils.tensorboard.summary import hparams

        for summary in hparams(hparams_of(self.config), {METRIC_TAG: float("nan")}):
            self.writer.file_writer.add_summary(summary)

    def flush(self) -> None:
        if self.writer is not None:
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def rebuild(run_dir: Path, config: dict, enabled: bool = True, say=print) -> Board:
    """The run's events written anew from its CSVs (earlier events removed): what a resume starts from, and what
    a finished run's events are. Returns the open writer, to go on with."""
    run_dir = Path(run_dir)
    shutil.rmtree(run_dir / BOARD_DIR, ignore_errors=True)
    board = Board(run_dir, config, enabled, say)
    if board.on:
        train_rows, eval_rows = read_rows(run_dir / TRAIN_NAME), read_rows(run_dir / EVAL_NAME)
        board.hparams()
        for row in train_rows:
            board.train_row(row)
        for row in eval_rows:
            board.eval_row(row)
        board.flush()
    return board

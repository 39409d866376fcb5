"""A run directory's files as one object: the trainer's writer of its CSV logs and of meta.json (rewritten
atomically on every change). The layout: ccfdm.harness.run_layout. Standard library only."""

from __future__ import annotations

import os
from pathlib import Path

from ccfdm.harness.disk import atomic_write_text
from ccfdm.harness.record_csv import EVAL_FIELDS, CSVLog
from ccfdm.harness.run_layout import (
    CHECKPOINT_DIR,
    CHECKPOINT_NAME,
    CONFIG_NAME,
    EVAL_NAME,
    META_NAME,
    REPLAY_DIR,
    STOP_NAME,
    TRAIN_NAME,
)
from ccfdm.harness.run_meta import read_meta, sealed_meta_text


class RunRecord:
    """The files of one run directory; meta.json is rewritten atomically on every change."""

    def __init__(self, run_dir: str | os.PathLike):
        self.dir = Path(run_dir)
        self.meta_path = self.dir / META_NAME
        self.config_path = self.dir / CONFIG_NAME
        self.checkpoint_dir = self.dir / CHECKPOINT_DIR
        self.checkpoint_path = self.checkpoint_dir / CHECKPOINT_NAME
        self.replay_dir = self.checkpoint_dir / REPLAY_DIR
        self.eval = CSVLog(self.dir / EVAL_NAME, EVAL_FIELDS)
        self.train = CSVLog(self.dir / TRAIN_NAME)
        self.meta: dict = {}
        if self.meta_path.exists():
            try:
                self.meta = read_meta(self.meta_path)
            except ValueError as err:
                reason = str(err).removeprefix("meta.json is ")  # the path already names the file
                raise ValueError(f"{self.meta_path}: {reason}; "
                                 "nothing was changed: repair or remove the run dir") from None

    def exists(self) -> bool:
        return self.meta_path.exists()

    @property
    def stop_path(self) -> Path:
        return self.dir / STOP_NAME

    def write_meta(self, **updates) -> None:
        self.meta.update(updates)
        self.dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.meta_path, sealed_meta_text(self.meta))

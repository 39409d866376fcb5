"""Helpers shared by the sweep launcher and the tuner: isolated config composition, run locks,
list parsing and a read-only scan of existing run directories."""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import socket
from dataclasses import dataclass
from pathlib import Path

from hydra.core.global_hydra import GlobalHydra
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from ccfdm.harness.hydra_config import compose
from ccfdm.harness.run_record.layout import META_NAME, find_runs
from ccfdm.harness.run_record.logs import EvalFormatError, eval_returns
from ccfdm.harness.run_record.record import read_meta

SWEEPS_DIR = Path(__file__).resolve().parent
LOCK_NAME = "checkpoints/.sweep.lock"  # inside the run dir; checkpoints/ is git-ignored


def compose_run(overrides: list[str]) -> DictConfig:
    """`ccfdm.harness.hydra_config.compose(overrides)`, also from inside a running Hydra app (a sweep job).

    Hydra's compose API refuses to initialise while an app holds GlobalHydra, so the app's
    instance is set aside for the call and put back afterwards. Hydra's own override errors
    (an unknown key, a bad value) come back as ValueError."""
    gh = GlobalHydra.instance()
    saved = gh.hydra
    gh.clear()
    try:
        return compose(overrides)
    except (HydraException, OmegaConfBaseException) as err:
        raise ValueError(f"overrides {' '.join(overrides)}: {str(err).splitlines()[0]}") from None
    finally:
        gh.clear()
        if saved is not None:
            gh.initialize(saved)


def parse_list(text: str | None, field: str) -> list[str] | None:
    """'a,b, c' -> ['a', 'b', 'c']; None or '' -> None."""
    if text is None or not str(text).strip():
        return None
    items = [t.strip() for t in str(text).split(",") if t.strip()]
    if not items:
        raise ValueError(f"{field}: empty list {text!r}")
    return items


def parse_seeds(text: str | None, field: str = "seeds") -> list[int] | None:
    """'1,2,3' or '1-5' or '1-3,7' -> sorted unique ints."""
    items = parse_list(text, field)
    if items is None:
        return None
    seeds: list[int] = []
    for item in items:
        m = re.fullmatch(r"(\d+)-(\d+)", item)
        try:
            if m:
                lo, hi = int(m.group(1)), int(m.group(2))
                if lo > hi:
                    raise ValueError
                seeds += range(lo, hi + 1)
            else:
                seeds.append(int(item))
        except ValueError:
            raise ValueError(f"{field}: {item!r} is not a seed (non-negative integer) or a range a-b") from None
    if any(s < 0 for s in seeds):
        raise ValueError(f"{field}: seeds must be >= 0, got {text!r}")
    return sorted(set(seeds))


def parse_budget(text, field: str = "budget") -> int:
    """'500000', '500k', '1m' -> env steps."""
    s = str(text).strip().lower().replace("_", "")
    mult = 1
    if s.endswith("k"):
        s, mult = s[:-1], 1000
    elif s.endswith("m"):
        s, mult = s[:-1], 1_000_000
    try:
        value = int(float(s) * mult)
    except ValueError:
        raise ValueError(f"{field}: {text!r} is not a number of env steps (e.g. 500000 or 500k)") from None
    if value <= 0 or value != float(s) * mult:
        raise ValueError(f"{field}: must be a positive whole number of env steps, got {text!r}")
    return value


def split_method(method: str) -> tuple[str, str | None]:
    """'ccfdm+no_curiosity' -> ('ccfdm', 'no_curiosity'); 'rad' -> ('rad', None)."""
    agent, _, ablation = method.partition("+")
    return agent, (ablation or None)


# ---- locks: one process per run dir ------------------------------------------------------------
@contextlib.contextmanager
def flock(path: str | os.PathLike, owner_note: bool = False):
    """Hold an exclusive, non-blocking flock on `path`; yields False if another live process holds
    it (the lock dies with its process, so a crashed holder never keeps it)."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            yield False
            return
        if owner_note:
            os.ftruncate(fd, 0)
            os.write(fd, f"{socket.gethostname()} {os.getpid()}\n".encode())
        yield True
    finally:
        os.close(fd)


@contextlib.contextmanager
def run_lock(run_dir: str | os.PathLike):
    """One process per run dir: the lock file <run_dir>/checkpoints/.sweep.lock names its holder."""
    path = Path(run_dir) / LOCK_NAME
    path.parent.mkdir(parents=True, exist_ok=True)
    with flock(path, owner_note=True) as got:
        yield got


def lock_holder_pid(path: str | os.PathLike) -> int | None:
    """The pid that `flock(..., owner_note=True)` wrote into `path` ("<host> <pid>"), if that holder runs on
    this host and still holds the lock; else None."""
    if not lock_held(path):
        return None
    try:
        host, pid = Path(path).read_text().split()
    except (OSError, ValueError):
        return None
    return int(pid) if host == socket.gethostname() and pid.isdigit() else None


def lock_held(path: str | os.PathLike) -> bool:
    """True iff a live process holds an exclusive flock on `path` (no file: False). A probe: a shared
    lock, released at once, so it never keeps the holder-to-be from taking it."""
    if not Path(path).exists():
        return False
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def is_locked(run_dir: str | os.PathLike) -> bool:
    """True iff a live process holds the run dir's lock (no lock file: False)."""
    return lock_held(Path(run_dir) / LOCK_NAME)


# ---- existing runs (read only) -----------------------------------------------------------------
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

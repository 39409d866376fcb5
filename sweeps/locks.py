"""Locks: one process per run directory (and per campaign store), held with flock, so they die with their holder;
the holder's host and pid kept in the lock file."""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
from pathlib import Path

LOCK_NAME = "checkpoints/.sweep.lock"  # inside the run dir; checkpoints/ is git-ignored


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

"""Writes that a kill or a full disk cannot leave half done: the suite's one atomic write, and what counts as
running out of space. Standard library only."""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

# The errors of a write that ran out of room (a full device, a quota).
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


_LOW_SPACE_BYTES = 64 * 1024


class DiskFull(OSError):
    """A write that ran out of space, with the path it was writing (its `filename`)."""

    def __init__(self, path: Path):
        super().__init__(errno.ENOSPC, "no space left on the device", str(path))


def out_of_space(exc: BaseException, directory: Path) -> bool:
    """Whether a failed write ran out of space: ENOSPC / EDQUOT, or (writers such as torch.save that report a
    failed write without its errno) an error while the directory's device has all but no space left."""
    if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
        return True
    if isinstance(exc, (KeyboardInterrupt, SystemExit)):
        return False
    try:
        return shutil.disk_usage(directory).free < _LOW_SPACE_BYTES
    except OSError:
        return False


def atomic_write(path: Path, write, tmp_name: str | None = None) -> None:
    """The one atomic write of the suite: `write(f)` into a temporary file beside `path`, fsync, rename. A kill
    leaves the old file or the new one, never a part. A write that fails removes its temporary file (a full disk
    gets its room back) and leaves the old file; out of space, it raises DiskFull naming `path`. `tmp_name`:
    another temporary name (writers that may run at once, or a suffix a library insists on)."""
    tmp = path.with_name(tmp_name or path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as exc:
        full = out_of_space(exc, path.parent)
        tmp.unlink(missing_ok=True)
        if full:
            raise DiskFull(path) from exc
        raise
    os.replace(tmp, path)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())

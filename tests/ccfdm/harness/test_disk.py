"""The one atomic write: a write that runs out of space leaves the old file and no part."""

import errno

import pytest

from ccfdm.harness.run_record import disk


def test_a_failed_atomic_write_leaves_the_old_file_and_no_part(tmp_path):
    path = tmp_path / "meta.json"
    path.write_text("old")

    def full(f):
        f.write(b"new, half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(disk.DiskFull) as caught:
        disk.atomic_write(path, full)
    assert caught.value.filename == str(path) and caught.value.errno == errno.ENOSPC
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["meta.json"]

"""The CSV logs: a row that does not fit leaves no part behind."""

import errno

import pytest

from ccfdm.harness.run_record import disk
from ccfdm.harness.run_record.record import CSVLog


def test_a_csv_row_that_does_not_fit_leaves_no_part_behind(tmp_path, monkeypatch):
    log = CSVLog(tmp_path / "eval.csv", ["env_step", "mean_return"])
    log.write({"env_step": 0, "mean_return": 1.0})
    before = (tmp_path / "eval.csv").read_bytes()
    real_open = open

    class FullFile:
        def __init__(self, *a, **k):
            self.f = real_open(*a, **k)

        def write(self, text):
            self.f.write(text[:3])
            self.f.flush()
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    monkeypatch.setattr("builtins.open", FullFile)
    with pytest.raises(disk.DiskFull):
        log.write({"env_step": 1000, "mean_return": 2.0})
    monkeypatch.undo()
    assert (tmp_path / "eval.csv").read_bytes() == before

"""The test session's throwaway cache ($CCFDM_CACHE, tests/conftest.py): one per session, shared by its xdist
workers and the processes they start, and gone when the session ends."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PROBE = '''
import os, subprocess, sys
from pathlib import Path

import pytest


@pytest.mark.parametrize("k", range(4))
def test_write_into_the_cache(k):
    cache = Path(os.environ["CCFDM_CACHE"])
    (cache / f"written-{k}").write_text("x")
    # a process the test starts (a run, a campaign worker) sees the same cache
    child = subprocess.run([sys.executable, "-c", "import os; print(os.environ['CCFDM_CACHE'])"],
                           capture_output=True, text=True, check=True)
    Path(os.environ["SEEN_DIR"], f"{k}-{os.environ.get('PYTEST_XDIST_WORKER', 'main')}").write_text(
        str(cache) + "\\n" + child.stdout)
'''


def test_a_session_with_two_workers_shares_one_cache_and_leaves_none_behind(tmp_path):
    scratch, seen = tmp_path / "tmp", tmp_path / "seen"
    scratch.mkdir()
    seen.mkdir()
    (tmp_path / "test_probe.py").write_text(PROBE)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTEST_") and k != "CCFDM_CACHE"}
    env.update(TMPDIR=str(scratch), SEEN_DIR=str(seen), PYTHONPATH=str(ROOT))
    got = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "2", "-p", "tests.conftest", "-p",
                          "no:cacheprovider", "--rootdir", str(tmp_path), str(tmp_path / "test_probe.py")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert got.returncode == 0, got.stdout + got.stderr
    assert "4 passed" in got.stdout
    records = [p.read_text().split() for p in seen.iterdir()]
    assert {p.name.split("-")[1] for p in seen.iterdir()} == {"gw0", "gw1"}  # both workers wrote
    caches = {path for record in records for path in record}
    assert len(caches) == 1 and Path(caches.pop()).parent == scratch  # one cache, in the session's temp dir
    assert list(scratch.glob("ccfdm-test-cache-*")) == []  # and it is gone

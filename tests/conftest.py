import atexit
import os
import shutil
import tempfile

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # Parallel workers share the cores: one torch (OpenMP) thread each, set before torch is imported. More threads
    # than cores spin-wait and slow every worker (the fast tier on 2 cores took twice the CPU time).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("RERUN", "off")
# The conv-compute measurements and bundle downloads of test runs go to a throwaway cache, not the user's. The
# process that makes it removes it at exit; the xdist workers and the runs the tests start inherit it.
if not os.environ.get("CCFDM_CACHE"):
    _test_cache = tempfile.mkdtemp(prefix="ccfdm-test-cache-")
    os.environ["CCFDM_CACHE"] = _test_cache
    atexit.register(shutil.rmtree, _test_cache, True)


@pytest.fixture(scope="session", autouse=True)
def _headless_gl():
    """Pick the GL backend once (EGL, else OSMesa) so each test's env needs no probe."""
    from ccfdm.harness.envs import configure_gl

    configure_gl()


from tests.tiny_configs import make_tiny_cfg  # noqa: E402


@pytest.fixture
def tiny_cfg():
    return make_tiny_cfg

import os
import tempfile

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("RERUN", "off")
# The conv-compute measurements of test runs go to a throwaway cache, not the user's.
os.environ.setdefault("CCFDM_CACHE", tempfile.mkdtemp(prefix="ccfdm-test-cache-"))


@pytest.fixture(scope="session", autouse=True)
def _headless_gl():
    """Pick the GL backend once (EGL, else OSMesa) so each test's env needs no probe."""
    from ccfdm.harness.envs import configure_gl

    configure_gl()


from tests.tiny_configs import make_tiny_cfg  # noqa: E402


@pytest.fixture
def tiny_cfg():
    return make_tiny_cfg

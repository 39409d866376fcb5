import atexit
import fcntl
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import NamedTuple

import pytest

if os.environ.get("PYTEST_XDIST_WORKER") or os.environ.get("CCFDM_CLUSTER_TESTS"):
    # Parallel workers share the cores: one torch (OpenMP) thread each, set before torch is imported. More threads
    # than cores spin-wait and slow every worker (the fast tier on 2 cores took twice the CPU time). The cluster
    # tier's processes too: it runs beside the system tier's workers, and its tests start two tune workers at once.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("RERUN", "off")
# The conv-compute measurements and bundle downloads of test runs go to a throwaway cache, not the user's. The
# process that makes it removes it at exit; the xdist workers and the runs the tests start inherit it.
if not os.environ.get("CCFDM_CACHE"):
    _test_cache = tempfile.mkdtemp(prefix="ccfdm-test-cache-")
    os.environ["CCFDM_CACHE"] = _test_cache
    atexit.register(shutil.rmtree, _test_cache, True)


def pytest_sessionfinish(session, exitstatus):
    """With CCFDM_NONE_SELECTED_OK=1 (the parts of `make test-system`), a session that selects no test passes: a
    PYTEST_ARGS=-k ... that selects tests of one part only does not fail the others."""
    if exitstatus == pytest.ExitCode.NO_TESTS_COLLECTED and os.environ.get("CCFDM_NONE_SELECTED_OK") == "1":
        session.exitstatus = pytest.ExitCode.OK


@pytest.fixture(scope="session", autouse=True)
def _headless_gl():
    """Pick the GL backend once (EGL, else OSMesa) so each test's env needs no probe."""
    from ccfdm.harness.envs import configure_gl

    configure_gl()


from tests.tiny_configs import make_tiny_cfg  # noqa: E402


@pytest.fixture
def tiny_cfg():
    return make_tiny_cfg


def _random_batch(batch_size, obs_shape, action_dim=1, seed=0, pixels=True, *, generator=None,
                  action_range=(-1.0, 1.0), reward_high=1.0):
    """A replay Batch of random transitions: obs and next_obs uint8 pixels in 0..255 (pixels=False: float32
    state features, standard normal), actions uniform in action_range, rewards uniform in [0, reward_high),
    discount 1.

    Drawn from one torch.Generator (seeded with `seed`, or `generator` to draw several batches from one stream)
    in the order obs, action, reward, next_obs: the tests that pin numbers rely on these exact draws."""
    import torch

    from ccfdm.harness.replay import Batch

    g = torch.Generator().manual_seed(seed) if generator is None else generator
    shape = (batch_size, *obs_shape)

    def obs():
        if pixels:
            return torch.randint(0, 256, shape, dtype=torch.uint8, generator=g)
        return torch.randn(shape, generator=g)

    first = obs()
    action = torch.rand(batch_size, action_dim, generator=g)
    low, high = action_range
    if (low, high) != (0.0, 1.0):
        action = action * (high - low) + low
    reward = torch.rand(batch_size, 1, generator=g)
    if reward_high != 1.0:
        reward = reward * reward_high
    return Batch(obs=first, action=action, reward=reward, discount=torch.ones(batch_size, 1), next_obs=obs())


@pytest.fixture
def random_batch():
    """random_batch(batch_size, obs_shape, action_dim=1, seed=0, pixels=True, ...) -> a random replay Batch."""
    return _random_batch


class PinnedRun(NamedTuple):
    dir: Path  # the finished run (its config: tests/ccfdm/test_determinism.py `pinned_cfg`)
    values: dict  # what the determinism test compares with the committed values (`run_pinned`)


def _shared_session_dir(tmp_path_factory) -> Path:
    """A folder of this test session that its xdist workers share (each worker's base temp is a child of it)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def pinned_run(tmp_path_factory):
    """pinned_run(agent) -> PinnedRun: the agent's short pinned run of tests/ccfdm/test_determinism.py, trained once
    per test session whichever worker asks first (the others wait for it, then read it), so that the end-to-end
    checks of tests/baselines read the run the determinism check compares instead of training their own."""
    from tests.ccfdm.test_determinism import run_pinned

    root = _shared_session_dir(tmp_path_factory) / "pinned-runs"
    root.mkdir(exist_ok=True)
    known: dict[str, PinnedRun] = {}

    def get(agent: str) -> PinnedRun:
        if agent not in known:
            values_path = root / f"{agent}.json"
            with open(root / f"{agent}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if not values_path.exists():
                    shutil.rmtree(root / agent, ignore_errors=True)  # a run left half-trained by a failed try
                    values = run_pinned(agent, root)
                    tmp = values_path.with_suffix(".tmp")
                    tmp.write_text(json.dumps(values))
                    tmp.replace(values_path)
            known[agent] = PinnedRun(root / agent, json.loads(values_path.read_text()))
        return known[agent]

    return get

"""The test session's throwaway cache ($CCFDM_CACHE, tests/conftest.py): one per session, shared by its xdist
workers and the processes they start, and gone when the session ends. The random_batch fixture's draws."""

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


def test_random_batch_draws_obs_action_reward_next_obs_in_that_order_from_its_seed(random_batch):
    """The order the tests that pin numbers rely on (the SAC, CCFDM and ablation updates on fixed batches)."""
    import torch

    g = torch.Generator().manual_seed(4)
    by_hand = (torch.randint(0, 256, (6, 9, 8, 8), dtype=torch.uint8, generator=g),
               torch.rand(6, 2, generator=g) * 2 - 1, torch.rand(6, 1, generator=g), torch.ones(6, 1),
               torch.randint(0, 256, (6, 9, 8, 8), dtype=torch.uint8, generator=g))
    batch = random_batch(6, (9, 8, 8), 2, seed=4)
    assert all(a.dtype == b.dtype and torch.equal(a, b) for a, b in zip(batch, by_hand, strict=True))
    state = random_batch(6, (5,), seed=4, pixels=False, action_range=(0.0, 1.0), reward_high=3.0)
    assert state.obs.dtype == state.next_obs.dtype == torch.float32 and state.obs.shape == (6, 5)
    assert state.action.min() >= 0 and state.action.max() < 1 and state.reward.min() >= 0 and state.reward.max() < 3
    g = torch.Generator().manual_seed(4)
    first, second = random_batch(6, (9, 8, 8), 2, generator=g), random_batch(6, (9, 8, 8), 2, generator=g)
    assert torch.equal(first.obs, batch.obs) and not torch.equal(second.obs, first.obs), "one stream, drawn on"

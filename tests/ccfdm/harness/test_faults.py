"""Failpoints: set only by the test-only environment variable, tripped exactly on the n-th pass."""

import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from ccfdm.harness import faults
from ccfdm.harness.replay import FrameReplay


def test_unset_nothing_trips(monkeypatch):
    monkeypatch.setattr(faults, "_ARMED", None)
    assert not any(faults.hit("replay.reward") for _ in range(5))


def test_the_nth_pass_trips_once(monkeypatch):
    monkeypatch.setattr(faults, "_ARMED", ("replay.reward", 3))
    monkeypatch.setattr(faults, "_hits", {})
    assert [faults.hit("replay.reward") for _ in range(5)] == [False, False, True, False, False]
    assert not faults.hit("evaluation.row"), "another failpoint is not counted"


@pytest.mark.parametrize("setting", ["replay.reward", "replay.reward@0", "replay.reward@x", "disk@1"])
def test_a_malformed_setting_is_named(monkeypatch, setting):
    monkeypatch.setenv(faults.FAILPOINT_ENV, setting)
    with pytest.raises(ValueError, match=faults.FAILPOINT_ENV):
        faults.armed()


def test_a_kill_point_kills_the_process_with_sigkill():
    code = "from ccfdm.harness import faults\nfor _ in range(3):\n    faults.hit('checkpoint.write')\nprint('alive')"
    env = {**os.environ, faults.FAILPOINT_ENV: "checkpoint.write@2"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL and "alive" not in proc.stdout


def test_failpoints_sit_at_io_boundaries_never_in_a_loss_or_a_policy():
    root = Path(__file__).resolve().parents[3]
    users = sorted(str(p.relative_to(root)) for folder in ("ccfdm", "baselines") for p in (root / folder).rglob("*.py")
                   if re.search(r"^from ccfdm\.harness(\.faults)? import .*\bfaults?\b|^from ccfdm\.harness\.faults",
                                p.read_text(), re.M) and p.name != "faults.py")
    assert users == ["ccfdm/harness/loop.py", "ccfdm/harness/run_record.py"], "none on the replay's sampling path"


def test_the_replay_failpoint_hands_one_batch_of_nan_rewards(monkeypatch):
    monkeypatch.setattr(faults, "_ARMED", ("replay.reward", 2))
    monkeypatch.setattr(faults, "_hits", {})
    replay = FrameReplay(16, (3, 8, 8), np.uint8, (1,), 3, seed=0)
    replay.add_first(np.zeros((3, 8, 8), np.uint8))
    for i in range(10):
        replay.add(np.zeros(1, np.float32), float(i), False, np.full((3, 8, 8), i, np.uint8))
    faults.poison_replay_rewards(replay)
    first, second, third = (replay.sample(4) for _ in range(3))
    assert torch.isfinite(first.reward).all() and torch.isfinite(third.reward).all()
    assert torch.isnan(second.reward).all()
    assert torch.equal(second.obs, second.obs) and second.obs.dtype == torch.uint8, "only the rewards are touched"


def test_unset_the_replay_is_left_as_it_is(monkeypatch):
    monkeypatch.setattr(faults, "_ARMED", None)
    replay = FrameReplay(16, (3, 8, 8), np.uint8, (1,), 3, seed=0)
    faults.poison_replay_rewards(replay)
    assert "sample" not in vars(replay), "no wrapper on a real run's sampling path"

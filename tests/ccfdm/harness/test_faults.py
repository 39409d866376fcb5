"""Failpoints: set only by the test-only environment variable, tripped exactly on the n-th pass."""

import os
import signal
import subprocess
import sys

import pytest

from ccfdm.harness import faults


def test_unset_nothing_trips(monkeypatch):
    monkeypatch.setattr(faults, "_ARMED", None)
    assert not any(faults.hit("critic_loss") for _ in range(5))


def test_the_nth_pass_trips_once(monkeypatch):
    monkeypatch.setattr(faults, "_ARMED", ("critic_loss", 3))
    monkeypatch.setattr(faults, "_hits", {})
    assert [faults.hit("critic_loss") for _ in range(5)] == [False, False, True, False, False]
    assert not faults.hit("evaluation.episode"), "another failpoint is not counted"


@pytest.mark.parametrize("setting", ["critic_loss", "critic_loss@0", "critic_loss@x", "disk@1"])
def test_a_malformed_setting_is_named(monkeypatch, setting):
    monkeypatch.setenv(faults.FAILPOINT_ENV, setting)
    with pytest.raises(ValueError, match=faults.FAILPOINT_ENV):
        faults.armed()


def test_a_kill_point_kills_the_process_with_sigkill():
    code = "from ccfdm.harness import faults\nfor _ in range(3):\n    faults.hit('checkpoint.write')\nprint('alive')"
    env = {**os.environ, faults.FAILPOINT_ENV: "checkpoint.write@2"}
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL and "alive" not in proc.stdout

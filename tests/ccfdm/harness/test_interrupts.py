"""SIGTERM / SIGINT deferred to the training loop's safe points (ccfdm.harness.interrupts)."""

import json
import os
import signal

import numpy as np
import pytest
import torch

from ccfdm.harness import interrupts
from ccfdm.harness.benchmark import evaluate_policy
from ccfdm.harness.envs import DMCEnv
from ccfdm.harness.loop import RunInterrupted, run


@pytest.fixture
def deferred():
    interrupts.defer()
    yield
    interrupts.restore()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_deferred_signal_is_raised_at_the_next_check_only_and_once(deferred, sig):
    os.kill(os.getpid(), sig)
    sum(i * i for i in range(100_000))  # library code running meanwhile: nothing is raised inside it
    with pytest.raises(KeyboardInterrupt, match=sig.name):
        interrupts.check()
    interrupts.check()  # delivered: the next safe point passes


def test_the_same_signal_twice_raises_at_once(deferred):
    os.kill(os.getpid(), signal.SIGINT)
    with pytest.raises(KeyboardInterrupt, match="SIGINT"):
        os.kill(os.getpid(), signal.SIGINT)
        sum(i for i in range(100_000))


def test_restore_gives_python_its_defaults_back():
    interrupts.defer()
    interrupts.restore()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
    interrupts.check()  # nothing deferred: a no-op


class ZeroPolicy:
    def act(self, obs, eval_mode):
        return np.zeros(1, dtype=np.float32)


def test_a_signal_during_an_evaluation_ends_it_before_the_next_env_step(deferred):
    env = DMCEnv("cartpole_swingup", action_repeat=8, seed=0, obs_type="state")
    steps = []
    original = env.step

    def counted(action):
        steps.append(1)
        return original(action)

    env.step = counted

    def signal_at_episode(i):
        if i == 1:
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        evaluate_policy(ZeroPolicy(), env, episodes=3, before_episode=signal_at_episode)
    assert len(steps) == 125, "episode 0 whole (1000 / 8 env steps), no step of episode 1"


def test_the_loop_ends_a_signalled_run_as_interrupted_at_the_env_step_it_was_signalled(deferred, tiny_cfg, tmp_path):
    cfg = tiny_cfg(tmp_path / "r", agent="sac_state", env_steps=4000)
    signalled = []

    def on_eval(env_step, mean_return):  # the signal lands right after the evaluation at 1000
        if env_step == 1000:
            signalled.append(env_step)
            os.kill(os.getpid(), signal.SIGTERM)

    with pytest.raises(RunInterrupted, match="interrupted by SIGTERM at env step 1000"):
        run(cfg, on_eval=on_eval)
    meta = json.loads((tmp_path / "r" / "meta.json").read_text())
    assert signalled == [1000] and meta["status"] == "interrupted"
    assert meta["failure"]["env_step"] == 1000
    state = torch.load(tmp_path / "r" / "checkpoints" / "latest.pt", weights_only=False)
    assert state["counters"]["env_step"] == meta["failure"]["last_good_checkpoint_env_step"]

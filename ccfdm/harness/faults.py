"""Failpoints: named places in the harness where a test-only setting makes a run fail as a real fault would, at
an exact moment (`make soak` and the tests use them; databases test crash recovery the same way).

    CCFDM_FAILPOINT=<name>@<n>    the n-th time (1-based) the run passes <name>

    checkpoint.write     the checkpoint's bytes are written but not yet renamed in: the process kills itself (SIGKILL)
    evaluation.row       an evaluation has played its episodes, its row not yet written: the process kills itself
    replay.reward        that sampled batch's rewards come back NaN, as from a corrupted replay: the critic loss of
                         that update is NaN, and the run must fail, naming it

They sit at the I/O boundaries (a file written, a row written, a batch read), never inside a loss or a policy.
replay.reward is installed from outside the replay (`poison_replay_rewards` wraps its `sample` when it is set),
so the sampling path of every real run holds no test hook.

Unset, as in every real run, `hit` is one dictionary lookup. Standard library only.
"""

from __future__ import annotations

import os
import signal

FAILPOINT_ENV = "CCFDM_FAILPOINT"
FAILPOINTS = ("checkpoint.write", "evaluation.row", "replay.reward")
KILL_POINTS = ("checkpoint.write", "evaluation.row")  # the others return True and let the caller fail
_hits: dict[str, int] = {}


def armed() -> tuple[str, int] | None:
    """The failpoint this process is set to trip, or None; a malformed setting raises ValueError naming it."""
    setting = os.environ.get(FAILPOINT_ENV)
    if not setting:
        return None
    name, _, count = setting.partition("@")
    if name not in FAILPOINTS or not count.isdigit() or int(count) < 1:
        raise ValueError(f"{FAILPOINT_ENV}: {setting!r} is not <name>@<n> with a name of {', '.join(FAILPOINTS)}")
    return name, int(count)


_ARMED = armed()


def hit(name: str) -> bool:
    """Count a pass through `name`; True when this pass is the one set to trip (then SIGKILL for the kill points)."""
    if _ARMED is None or _ARMED[0] != name:
        return False
    _hits[name] = _hits.get(name, 0) + 1
    if _hits[name] != _ARMED[1]:
        return False
    if name in KILL_POINTS:
        os.kill(os.getpid(), signal.SIGKILL)
    return True


def poison_replay_rewards(replay) -> None:
    """Where replay.reward is set, wrap `replay.sample` so that the batch of the n-th sample comes back with NaN
    rewards, as from a corrupted replay (the rest of the batch untouched); otherwise leave the replay as it is."""
    if _ARMED is None or _ARMED[0] != "replay.reward":
        return
    sample = replay.sample

    def sample_then_poison(*args, **kwargs):
        batch = sample(*args, **kwargs)
        return batch._replace(reward=batch.reward * float("nan")) if hit("replay.reward") else batch

    replay.sample = sample_then_poison

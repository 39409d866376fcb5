"""Frame-once replay: stacks rebuilt by index never cross episode starts, also after the ring wraps."""

import numpy as np
import pytest
import torch

from ccfdm.harness.replay import FrameReplay


def frame(value):
    return np.full((3, 4, 4), value, dtype=np.uint8)


def fill(replay, episodes, length):
    """Episode e, step t writes frames of value 10*e + t (t = 0 for the reset frame)."""
    for e in range(episodes):
        replay.add_first(frame(10 * e))
        for t in range(1, length + 1):
            replay.add(np.array([e + t / 100], np.float32), reward=float(t), discount=1.0, next_frame=frame(10 * e + t))


def stack_values(stack):  # [9, 4, 4] -> the three frame values
    return [int(stack[3 * i, 0, 0]) for i in range(3)]


def expected(e, t):
    """Stack ending at step t of episode e: earlier frames clamp to the reset frame."""
    return [10 * e + max(t - 2, 0), 10 * e + max(t - 1, 0), 10 * e + t]


def test_stacks_at_episode_start_middle_and_end():
    replay = FrameReplay(100, (3, 4, 4), np.uint8, (1,), frame_stack=3, seed=0)
    fill(replay, episodes=3, length=5)
    assert len(replay) == 15
    a = np.arange(replay.total)
    a = a[replay._valid(a)]
    obs_idx, next_idx = replay.stack_indices(a)
    for abs_i, o, n in zip(a, obs_idx, next_idx):
        e, t = divmod(int(abs_i), 6)
        assert [int(replay.frames[i, 0, 0, 0]) for i in n] == expected(e, t)
        assert [int(replay.frames[i, 0, 0, 0]) for i in o] == expected(e, t - 1)


def test_sample_returns_batched_consistent_tensors():
    replay = FrameReplay(100, (3, 4, 4), np.uint8, (1,), frame_stack=3, seed=0)
    fill(replay, episodes=4, length=5)
    batch = replay.sample(64)
    assert batch.obs.shape == (64, 9, 4, 4) and batch.obs.dtype == torch.uint8
    assert batch.next_obs.shape == (64, 9, 4, 4)
    assert batch.action.shape == (64, 1) and batch.reward.shape == (64, 1) and batch.discount.shape == (64, 1)
    for i in range(64):
        nxt = stack_values(batch.next_obs[i])
        e, t = divmod(nxt[-1], 10)
        assert t >= 1, "a reset frame never ends a transition"
        assert nxt == expected(e, t) and stack_values(batch.obs[i]) == expected(e, t - 1)
        assert batch.reward[i, 0] == t
        assert batch.action[i, 0] == pytest.approx(e + t / 100)


def test_ring_wrap_never_returns_overwritten_frames():
    replay = FrameReplay(17, (3, 4, 4), np.uint8, (1,), frame_stack=3, seed=1)
    fill(replay, episodes=7, length=5)  # 42 slots written into 17
    assert replay.total == 42
    for _ in range(50):
        batch = replay.sample(32)
        for i in range(32):
            nxt = stack_values(batch.next_obs[i])
            e, t = divmod(nxt[-1], 10)
            assert nxt == expected(e, t) and stack_values(batch.obs[i]) == expected(e, t - 1)
            assert 6 * e + t >= replay.total - replay.capacity + min(3, t), "oldest frame still in the ring"


def test_memory_is_one_frame_per_slot():
    replay = FrameReplay(1000, (3, 100, 100), np.uint8, (6,), frame_stack=3)
    assert replay.frames.nbytes == 1000 * 30_000
    assert replay.bytes_per_slot <= 30_100  # 30,000 frame bytes + action, reward, discount, step index


def test_snapshots_are_incremental_and_restore_exactly(tmp_path):
    replay = FrameReplay(17, (3, 4, 4), np.uint8, (1,), frame_stack=3, seed=2)
    fill(replay, episodes=2, length=5)
    first = replay.save_new(tmp_path)
    fill(replay, episodes=3, length=5)
    second = replay.save_new(tmp_path)
    assert first.name == "chunk_000000000000_000000000012.npz"
    assert second.name == "chunk_000000000013_000000000030.npz"  # only the new slots, within the ring
    state = replay.state_dict()
    replay.prune_snapshots(tmp_path, replay.total)
    assert not first.exists(), "a chunk the ring has fully overwritten is never needed again"
    restored = FrameReplay(17, (3, 4, 4), np.uint8, (1,), frame_stack=3, seed=99)
    restored.load_snapshots(tmp_path, state)
    assert torch.equal(restored.frames, replay.frames)
    assert np.array_equal(restored.step_in_episode, replay.step_in_episode)
    a, b = replay.sample(16), restored.sample(16)
    assert all(torch.equal(x, y) for x, y in zip(a, b)), "same RNG state, same draw"


def test_snapshot_written_after_the_checkpoint_is_ignored(tmp_path):
    replay = FrameReplay(50, (3, 4, 4), np.uint8, (1,), frame_stack=3)
    fill(replay, episodes=1, length=5)
    replay.save_new(tmp_path)
    state = replay.state_dict()
    fill(replay, episodes=1, length=5)
    replay.save_new(tmp_path)  # killed before its checkpoint was renamed into place
    restored = FrameReplay(50, (3, 4, 4), np.uint8, (1,), frame_stack=3)
    restored.load_snapshots(tmp_path, state)
    assert restored.total == 6


def test_state_vectors_without_stacking():
    replay = FrameReplay(10, (5,), np.float32, (2,), frame_stack=1)
    replay.add_first(np.zeros(5, np.float32))
    replay.add(np.zeros(2, np.float32), 1.0, 1.0, np.ones(5, np.float32))
    batch = replay.sample(4)
    assert batch.obs.shape == (4, 5) and torch.all(batch.obs == 0) and torch.all(batch.next_obs == 1)

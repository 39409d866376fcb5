"""A replay buffer that stores each frame once and rebuilds frame stacks by index.

CURL-style buffers keep obs and next_obs stacks per transition: 2 x 9x100x100 = 180,000 bytes.
Here a ring of `capacity` slots holds one frame each (3x100x100 = 30,000 bytes) plus the
transition that ended in it (action, reward, discount). An episode's first frame (from reset)
occupies a slot of its own and ends no transition. The stacks of transition `a` are

    next_obs = frames[a - min(2, k_a)], frames[a - min(1, k_a)], frames[a]
    obs      = the same one slot earlier,

where k is the step within the episode, so a stack never crosses an episode start (early
frames repeat the first one, as the environment's own stacking does).

What a batch holds is the agent's to say (`ReplaySample`, its `replay_sample`): one transition (SAC), or n
transitions folded as DrQ-v2's replay folds them (its `replay_buffer.py`, `ReplayBuffer._sample`): the
discounted sum of n rewards, the product of n (env discount x gamma) as the bootstrap discount, next_obs the
stack n steps ahead; a start whose n steps would cross the episode's end is never drawn. Frames stay stored once:
the n-step stacks are rebuilt by index like the 1-step ones.

The ring can live on the training device (GPU) so sampling needs no host round trip: indices
are drawn on the host from a seeded numpy generator (cheap, checkpointable) and the gather
runs on the device. Snapshots are incremental: only slots written since the last one.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ccfdm.harness.run_record import atomic_write

_CHUNK = re.compile(r"chunk_(\d{12})_(\d{12})\.npz$")


class Batch(NamedTuple):
    obs: torch.Tensor  # [B, stack*C, H, W] uint8 (pixels) or [B, D] float32 (state)
    action: torch.Tensor  # [B, A]
    reward: torch.Tensor  # [B, 1] extrinsic, summed over the action repeat
    discount: torch.Tensor  # [B, 1] 1 unless terminal (DMC: always 1)
    next_obs: torch.Tensor


@dataclass(frozen=True)
class ReplaySample:
    """The batches an agent trains on. `nstep` transitions from one start, folded with `discount` (gamma): reward
    = sum_i gamma^i prod_{j<i} d_j r_i, discount = prod_i d_i gamma. The default (1, 1.0) is the transition as
    stored: reward r, discount d (1 unless terminal), the agent applies its own gamma."""

    nstep: int = 1
    discount: float = 1.0

    @property
    def one_step(self) -> bool:
        return self.nstep == 1 and self.discount == 1.0


ONE_STEP = ReplaySample()


class FrameReplay:
    def __init__(
        self,
        capacity: int,
        frame_shape: tuple[int, ...],
        frame_dtype,
        action_shape: tuple[int, ...],
        frame_stack: int,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ):
        if capacity <= frame_stack + 1:
            raise ValueError(f"replay_capacity: must exceed frame_stack + 1, got {capacity}")
        self.capacity = int(capacity)
        self.frame_stack = int(frame_stack)
        self.device = torch.device(device)
        torch_dtype = torch.uint8 if np.dtype(frame_dtype) == np.uint8 else torch.float32
        self.frames = torch.zeros((capacity, *frame_shape), dtype=torch_dtype, device=self.device)
        self.actions = torch.zeros((capacity, *action_shape), dtype=torch.float32, device=self.device)
        self.rewards = torch.zeros((capacity, 1), dtype=torch.float32, device=self.device)
        self.discounts = torch.zeros((capacity, 1), dtype=torch.float32, device=self.device)
        self.step_in_episode = np.zeros(capacity, dtype=np.int64)  # host copy drives sampling
        self.total = 0  # slots ever written (absolute index of the next slot)
        self.num_transitions = 0  # transitions ever added
        self.saved_upto = 0  # absolute index up to which snapshots exist
        self.rng = np.random.default_rng(seed)
        self._pin = self.device.type == "cuda"

    # ---- writing -------------------------------------------------------------------------------
    def _write(self, frame, k: int, action=None, reward=0.0, discount=1.0) -> None:
        slot = self.total % self.capacity
        self.frames[slot] = torch.as_tensor(frame, device=self.device)
        if action is not None:
            self.actions[slot] = torch.as_tensor(action, dtype=torch.float32, device=self.device)
        self.rewards[slot] = float(reward)
        self.discounts[slot] = float(discount)
        self.step_in_episode[slot] = k
        self.total += 1

    def add_first(self, frame: np.ndarray) -> None:
        """The frame returned by reset: starts an episode, ends no transition."""
        self._write(frame, 0)

    def add(self, action: np.ndarray, reward: float, discount: float, next_frame: np.ndarray) -> None:
        """The transition of one agent step, stored as the frame it led to."""
        if self.total == 0:
            raise RuntimeError("replay: add_first() must start an episode before add()")
        k = self.step_in_episode[(self.total - 1) % self.capacity] + 1
        self._write(next_frame, k, action, reward, discount)
        self.num_transitions += 1

    def __len__(self) -> int:
        """Transitions currently held (slots minus episode-start frames)."""
        lo = max(0, self.total - self.capacity)
        slots = np.arange(lo, self.total) % self.capacity
        return int(np.count_nonzero(self.step_in_episode[slots] >= 1))

    # ---- sampling ------------------------------------------------------------------------------
    def _valid(self, a: np.ndarray) -> np.ndarray:
        k = self.step_in_episode[a % self.capacity]
        oldest_needed = a - np.minimum(self.frame_stack, k)
        return (k >= 1) & (oldest_needed >= max(0, self.total - self.capacity))

    def _valid_window(self, a: np.ndarray, nstep: int) -> np.ndarray:
        """Starts whose `nstep` transitions are written and lie in one episode (DrQ-v2 draws a start from 1 to
        len - nstep + 1 of an episode: no window crosses its end)."""
        end = a + nstep - 1
        written = end < self.total
        k_end = self.step_in_episode[np.where(written, end, a) % self.capacity]
        return self._valid(a) & written & (k_end == self.step_in_episode[a % self.capacity] + nstep - 1)

    def sample_starts(self, batch_size: int, nstep: int) -> np.ndarray:
        """Absolute slots of `batch_size` n-step starts, uniform over the valid ones."""
        lo = max(0, self.total - self.capacity)
        if self.num_transitions < nstep:
            raise RuntimeError(f"replay: fewer than {nstep} transitions to sample {nstep}-step windows from")
        a = self.rng.integers(lo, self.total, size=batch_size)
        bad = ~self._valid_window(a, nstep)
        for _ in range(10_000):  # rejection keeps the draw uniform; a few slots per episode are invalid
            if not bad.any():
                return a
            a[bad] = self.rng.integers(lo, self.total, size=int(bad.sum()))
            bad = ~self._valid_window(a, nstep)
        raise RuntimeError(f"replay: no episode holds {nstep} consecutive transitions yet")

    def sample_indices(self, batch_size: int) -> np.ndarray:
        """Absolute slot indices of `batch_size` transitions, uniform over valid transitions."""
        lo = max(0, self.total - self.capacity)
        if self.num_transitions == 0:  # not len(): that scans the ring, this runs every update
            raise RuntimeError("replay: no transition to sample")
        a = self.rng.integers(lo, self.total, size=batch_size)
        bad = ~self._valid(a)
        while bad.any():  # rejection keeps the draw uniform; few slots are ever invalid
            a[bad] = self.rng.integers(lo, self.total, size=int(bad.sum()))
            bad = ~self._valid(a)
        return a

    def stack_indices(self, a: np.ndarray, nstep: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """Ring slots of the obs and next_obs stacks, each [B, frame_stack], oldest first; next_obs ends at the
        frame `nstep` transitions after obs."""
        k = self.step_in_episode[a % self.capacity][:, None]
        back = np.arange(self.frame_stack - 1, -1, -1)[None, :]  # 2, 1, 0
        end = a[:, None] + (nstep - 1)
        next_idx = end - np.minimum(back, k + (nstep - 1))
        obs_idx = (a[:, None] - 1) - np.minimum(back, k - 1)
        return obs_idx % self.capacity, next_idx % self.capacity

    def _gather(self, idx: torch.Tensor) -> torch.Tensor:
        frames = self.frames[idx]  # [B, stack, *frame_shape]
        return frames.flatten(1, 2) if frames.dim() > 3 else frames.flatten(1)

    def sample(self, batch_size: int, device: str | torch.device | None = None,
               kind: ReplaySample = ONE_STEP) -> Batch:
        if not kind.one_step:
            return self._finish(self.sample_nstep(batch_size, kind), device)
        a = self.sample_indices(batch_size)
        obs_idx, next_idx = self.stack_indices(a)
        host = torch.from_numpy(np.stack([obs_idx, next_idx]))
        if self._pin:
            host = host.pin_memory()
        idx = host.to(self.device, non_blocking=True)
        slot = idx[1, :, -1]
        batch = Batch(
            obs=self._gather(idx[0]),
            action=self.actions[slot],
            reward=self.rewards[slot],
            discount=self.discounts[slot],
            next_obs=self._gather(idx[1]),
        )
        return self._finish(batch, device)

    def sample_nstep(self, batch_size: int, kind: ReplaySample) -> Batch:
        """`kind.nstep` transitions from each start, folded as DrQ-v2's `ReplayBuffer._sample` folds them."""
        n = kind.nstep
        a = self.sample_starts(batch_size, n)
        obs_idx, next_idx = self.stack_indices(a, n)
        window = (a[:, None] + np.arange(n)[None, :]) % self.capacity
        host = torch.from_numpy(np.concatenate([obs_idx, next_idx, window], axis=1))
        if self._pin:
            host = host.pin_memory()
        idx = host.to(self.device, non_blocking=True)
        obs_idx, next_idx, window = idx.split([self.frame_stack, self.frame_stack, n], dim=1)
        rewards, discounts = self.rewards[window], self.discounts[window]  # [B, n, 1]
        reward = torch.zeros_like(rewards[:, 0])
        discount = torch.ones_like(discounts[:, 0])
        for i in range(n):
            reward += discount * rewards[:, i]
            discount *= discounts[:, i] * kind.discount
        return Batch(obs=self._gather(obs_idx), action=self.actions[window[:, 0]], reward=reward,
                     discount=discount, next_obs=self._gather(next_idx))

    def _finish(self, batch: Batch, device) -> Batch:
        if device is not None and torch.device(device) != self.device:
            batch = Batch(*(t.to(device, non_blocking=True) for t in batch))
        return batch

    # ---- memory --------------------------------------------------------------------------------
    @property
    def nbytes(self) -> int:
        tensors = (self.frames, self.actions, self.rewards, self.discounts)
        return sum(t.numel() * t.element_size() for t in tensors) + self.step_in_episode.nbytes

    @property
    def bytes_per_slot(self) -> float:
        return self.nbytes / self.capacity

    # ---- snapshots (incremental) ----------------------------------------------------------------
    def state_dict(self) -> dict:
        return {
            "total": self.total,
            "num_transitions": self.num_transitions,
            "rng": self.rng.bit_generator.state,
            "capacity": self.capacity,
        }

    def save_new(self, directory: str | os.PathLike) -> Path | None:
        """Write the slots added since the last snapshot as one chunk (atomic); `prune_snapshots` deletes dead ones."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        start = max(self.saved_upto, self.total - self.capacity)
        if start >= self.total:
            return None
        slots = np.arange(start, self.total) % self.capacity
        sl = torch.from_numpy(slots).to(self.device)
        path = directory / f"chunk_{start:012d}_{self.total:012d}.npz"
        arrays = dict(frames=self.frames[sl].cpu().numpy(), actions=self.actions[sl].cpu().numpy(),
                      rewards=self.rewards[sl].cpu().numpy(), discounts=self.discounts[sl].cpu().numpy(),
                      step_in_episode=self.step_in_episode[slots])
        # on disk before the checkpoint that needs it is renamed in
        atomic_write(path, lambda f: np.savez(f, **arrays), tmp_name=path.with_suffix(".tmp.npz").name)
        self.saved_upto = self.total
        return path

    def prune_snapshots(self, directory: str | os.PathLike, upto: int) -> None:
        """Delete chunks entirely older than the ring at `upto` (they can never be read again)."""
        for path, _start, end in _chunks(directory):
            if end <= upto - self.capacity:
                path.unlink()

    def load_snapshots(self, directory: str | os.PathLike, state: dict) -> None:
        """Rebuild the ring as it was when `state` was taken, from the chunks in `directory`."""
        if state["capacity"] != self.capacity:
            raise ValueError(
                f"replay_capacity: checkpoint has {state['capacity']}, config has {self.capacity}"
            )
        target = int(state["total"])
        pos = 0
        for path, start, end in _chunks(directory):
            if start >= target:
                continue  # written after the checkpoint we resume from
            if end > target or start > max(pos, target - self.capacity):  # overlap or a needed gap
                raise RuntimeError(f"replay snapshot: {path} does not fit the checkpoint (total={target})")
            try:
                data = np.load(path)
                arrays = {k: data[k] for k in data.files}
            except Exception as exc:
                raise RuntimeError(f"replay snapshot: cannot read {path}: {exc}") from exc
            abs_idx = np.arange(start, end)
            slots = torch.from_numpy(abs_idx % self.capacity).to(self.device)
            self.frames[slots] = torch.from_numpy(arrays["frames"]).to(self.device)
            self.actions[slots] = torch.from_numpy(arrays["actions"]).to(self.device)
            self.rewards[slots] = torch.from_numpy(arrays["rewards"]).to(self.device)
            self.discounts[slots] = torch.from_numpy(arrays["discounts"]).to(self.device)
            self.step_in_episode[abs_idx % self.capacity] = arrays["step_in_episode"]
            pos = end
        if pos != target:
            raise RuntimeError(f"replay snapshot: chunks in {directory} end at {pos}, checkpoint needs {target}")
        self.total = target
        self.saved_upto = target
        self.num_transitions = int(state["num_transitions"])
        self.rng.bit_generator.state = state["rng"]


class FixedBatchReplay:
    """Hands out the same batch on every sample: the update on a fixed batch (benchmarks, tests)."""

    def __init__(self, batch: Batch):
        self.batch = batch

    def sample(self, batch_size: int, device=None, kind: ReplaySample = ONE_STEP) -> Batch:
        return self.batch


def _chunks(directory) -> list[tuple[Path, int, int]]:
    directory = Path(directory)
    if not directory.exists():
        return []
    found = []
    for path in directory.iterdir():
        m = _CHUNK.match(path.name)
        if m:
            found.append((path, int(m.group(1)), int(m.group(2))))
    return sorted(found, key=lambda c: c[1])

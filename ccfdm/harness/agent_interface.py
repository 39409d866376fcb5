"""What the harness asks of an agent: the training loop, checkpoints, the viewer, the bench and the tools use no
more than this. `SACAgent` (ccfdm.harness.sac) is one implementation, DrQ-v2's DDPG agent (baselines/drqv2.py)
another; nothing here assumes a temperature, a tanh-Gaussian actor or 1-step batches.

The agent is built as `cls(obs_shape, action_shape, device, config)`, `config` its `Config` dataclass typed and
checked before compute (ccfdm.harness.agent_schema).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch

from ccfdm.harness.nets import ConvCompute
from ccfdm.harness.replay import ReplaySample


@runtime_checkable
class Agent(Protocol):
    name: str  # the agent's config name; a checkpoint of another agent is refused
    obs_type: str  # "pixels" or "state"
    batch_size: int
    num_updates: int  # updates taken (train.csv's `update`; the loop logs when it moves)
    replay_sample: ReplaySample  # the batches `update` draws (1-step; n-step for DrQ-v2)
    crops: bool  # the network sees a centre crop of the rendered frame (the viewer shows it)

    def conv_trunks(self) -> list[torch.nn.Module]:
        """The conv trunks an update runs, the online one first (the conv compute is measured on it, the bench
        counts passes through all); empty for state agents."""

    def set_conv_compute(self, compute: ConvCompute) -> None:
        """How the conv trunks run (chunks, memory format, precision); called before the first update."""

    def net_input(self, obs: torch.Tensor) -> torch.Tensor:
        """A batch of environment observations as the network sees them (e.g. the centre crop)."""

    def act(self, obs: np.ndarray, eval_mode: bool, env_step: int = 0) -> np.ndarray:
        """One action for one observation: deterministic in evaluation, exploring in training (`env_step`: the
        run's env step, for agents whose exploration follows a schedule)."""

    def inspect(self, obs: np.ndarray) -> dict[str, float]:
        """The evaluation action's values for the viewer: q1, q2 and, where the policy has one, its entropy."""

    def update(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        """Zero or one update from `replay.sample(batch_size, device, replay_sample)`; its metrics as device
        tensors (no host sync: the loop reads them back once per train.csv row)."""

    def state_dict(self) -> dict:
        """Everything a resume needs: networks, optimizers, counters ("name" and "modules" at the least; a
        networks-only copy drops "optimizers")."""

    def load_state_dict(self, state: dict) -> None:
        """The inverse of state_dict; ValueError if the state is another agent's."""

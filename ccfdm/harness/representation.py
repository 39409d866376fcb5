"""What the SAC agents with an auxiliary representation loss on the encoder share (CURL: baselines/curl.py, CCFDM:
ccfdm/agent.py), so that the SAC core (ccfdm.harness.sac) holds SAC alone: the loss's optimizers, how often it
steps (`aux_update_every`), and whether it steps in one backward with the critic (`update_schedule: merged`).
Each agent writes its own update from the core's named steps and these optimizers."""

from __future__ import annotations

import torch

from ccfdm.harness.agent_schema import RepresentationConfig
from ccfdm.harness.sac import SACAgent


class RepresentationAgent(SACAgent):
    """The SAC core with the optimizers of a representation loss (`build_aux_optimizer`), checkpointed with it."""

    Config = RepresentationConfig

    def __init__(self, obs_shape, action_shape, device, config: RepresentationConfig):
        super().__init__(obs_shape, action_shape, device, config)
        c = config
        self.aux_update_every, self.update_schedule = c.aux_update_every, c.update_schedule
        self.double_encoder_step = c.double_encoder_step
        self.aux_lr = c.aux_lr
        self.aux_opts: list[torch.optim.Optimizer] = []

    def build_aux_optimizer(self, aux_params) -> None:
        """Optimizers of the representation loss. Sequential schedules step the encoder with them (as CURL's code);
        `double_encoder_step` adds CURL's second Adam on the encoder (faithful mode). Under `merged` the critic's
        optimizer steps the encoder once for both losses."""
        encoder_params = list(self.critic.encoder.parameters())
        merged = self.update_schedule == "merged"
        params = list(aux_params) + ([] if merged else encoder_params)
        self.aux_opts = [torch.optim.Adam(params, lr=self.aux_lr)]
        if self.double_encoder_step and not merged:
            self.aux_opts.append(torch.optim.Adam(encoder_params, lr=self.aux_lr))

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {**super().optimizers(), **{f"aux{i}": opt for i, opt in enumerate(self.aux_opts)}}

"""CURL: Contrastive Unsupervised Representations for RL (Srinivas, Laskin & Abbeel, ICML 2020).

Relative to the SAC core: random 100 -> 84 crops, and an auxiliary InfoNCE loss between the
critic encoder's query q = f_q(o) (the crop the critic used) and the momentum (target) encoder's
key k = f_k(o_pos) of an independent crop of the same observation, bilinear similarity q^T W k,
every update. The official code holds the encoder in two Adam optimizers (encoder + CURL), so
the contrastive gradient steps it twice: `double_encoder_step: true` is that faithful mode.
"""

import torch
import torch.nn as nn

from ccfdm.harness.losses import info_nce
from ccfdm.harness.sac import SACAgent


class CURLAgent(SACAgent):
    uses_aux = True

    def __init__(self, obs_shape, action_shape, device, config):
        super().__init__(obs_shape, action_shape, device, config)
        z = self.critic.encoder.out_dim
        self.W = nn.Parameter(torch.rand(z, z, device=self.device))  # U[0, 1), as CURL
        self.build_aux_optimizer([self.W])

    def make_context(self, batch, env_step):
        ctx = super().make_context(batch, env_step)
        ctx.extra["obs_pos"] = self.augment(batch.obs)
        return ctx

    def auxiliary_loss(self, ctx, conv):
        with torch.no_grad():
            keys = self.critic_target.encoder(ctx.extra["obs_pos"])
        loss = info_nce(self.critic.encoder.head(conv), keys, self.W)
        ctx.metrics.update(curl_infonce=loss.detach(), aux_loss=loss.detach())  # names shared with CCFDM
        return loss

    def extra_state(self):
        return {"W": self.W.detach().clone()}

    def load_extra_state(self, state):
        with torch.no_grad():
            self.W.copy_(state["W"])

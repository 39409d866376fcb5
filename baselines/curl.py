"""CURL: Contrastive Unsupervised Representations for RL (Srinivas, Laskin & Abbeel, ICML 2020).

Relative to the SAC core: random 100 -> 84 crops, and an auxiliary InfoNCE loss between the
critic encoder's query q = f_q(o) (the crop the critic used) and the momentum (target) encoder's
key k = f_k(o_pos) of an independent crop of the same observation, bilinear similarity q^T W k,
every update, after the SAC steps (the official `CurlSacAgent.update`'s order). The official code
holds the encoder in two Adam optimizers (encoder + CURL), so the contrastive gradient steps it
twice: `double_encoder_step: true` is that faithful mode.
"""

from dataclasses import dataclass
from typing import ClassVar

import torch
import torch.nn as nn

from ccfdm.harness.agent_schema import RepresentationConfig
from ccfdm.harness.losses import info_nce
from ccfdm.harness.representation import RepresentationAgent


@dataclass
class CURLConfig(RepresentationConfig):
    pinned: ClassVar[dict[str, tuple[object, str]]] = {
        "update_schedule": ("code", "curl's update is its code's order (critic, actor, target EMA, contrastive step)")}


class CURLAgent(RepresentationAgent):
    Config = CURLConfig

    def __init__(self, obs_shape, action_shape, device, config: CURLConfig):
        super().__init__(obs_shape, action_shape, device, config)
        z = self.critic.encoder.out_dim
        self.W = nn.Parameter(torch.rand(z, z, device=self.device))  # U[0, 1), as CURL
        self.build_aux_optimizer([self.W])

    def update(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        """One update in the order of curl_sac.py's `CurlSacAgent.update`: update_critic, update_actor_and_alpha
        (every `actor_update_every`), the target EMA (every `target_update_every`), update_cpc (every
        `aux_update_every`)."""
        self.num_updates += 1
        batch = replay.sample(self.batch_size, self.device)
        # sample_cpc: a crop of obs and of next_obs, then an independent crop of obs, the positive
        obs = [self.augment(batch.obs) for _ in range(self.num_q_augs)]
        next_obs = [self.augment(batch.next_obs) for _ in range(self.num_target_augs)]
        obs_pos = self.augment(batch.obs)
        metrics = {}

        # update_critic (Eq. 3-4 of the SAC core), the encoder trained by the critic loss
        conv = [self.critic.encoder.trunk(o) for o in obs]
        with torch.no_grad():
            target_z_next = [self.critic_target.encoder(o) for o in next_obs]
        target_q = self.td_target_mean(batch.reward, batch.discount, next_obs, target_z_next)
        metrics.update(self.update_critic(conv, batch.action, target_q))

        # one conv pass of o at the critic's new weights: the actor's input (detached) and the query q (with grad)
        actor_due, cpc_due = self._due(self.actor_update_every), self._due(self.aux_update_every)
        if actor_due or cpc_due:
            conv_after = self.conv_pass(obs[0], grad=cpc_due)
        if actor_due:
            metrics.update(self.update_actor_and_alpha(conv_after))
        if self._due(self.target_update_every):
            self.update_target()
        if cpc_due:  # update_cpc, its keys from the key encoder as the EMA step left it
            loss = self.curl_loss(conv_after, obs_pos)
            metrics.update(curl_infonce=loss.detach(), aux_loss=loss.detach())  # names shared with CCFDM
            self._step(loss, self.aux_opts)
        metrics["batch_reward"] = batch.reward.mean()
        return metrics

    def curl_loss(self, conv: torch.Tensor, obs_pos: torch.Tensor) -> torch.Tensor:
        """CURL's InfoNCE: q = f_q(o) from `conv` (with grad into the encoder) against the keys k = f_k(o_pos) of
        the batch, bilinear q^T W k, the positives on the diagonal."""
        with torch.no_grad():
            keys = self.critic_target.encoder(obs_pos)
        return info_nce(self.critic.encoder.head(conv), keys, self.W)

    def extra_state(self):
        return {"W": self.W.detach().clone()}

    def load_extra_state(self, state):
        with torch.no_grad():
            self.W.copy_(state["W"])

"""The official CCFDM code's update, written out pass by pass (thanhkaist/CCFDM1,
`CurlSacAgentE2E_RI.update`): no shared encoder passes, sequential optimizer steps, in its order

    crops (sample_cpc: obs, next_obs, the positive) -> intrinsic reward (target encoder on o and o')
    -> critic -> actor & alpha -> target EMA
    -> contrastive step (0.8 FDM-InfoNCE + 0.2 CURL-InfoNCE; encoder in two Adam optimizers).

It is the yardstick of `CCFDMAgent` under the `ccfdm_code` preset: a test asserts that both give
the same parameters from the same state, batch and random seed, and `make bench` times both.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ccfdm.agent import CCFDMAgent
from ccfdm.harness.losses import info_nce
from ccfdm.harness.replay import Batch


def reference_update(agent: CCFDMAgent, batch: Batch, env_step: int) -> None:
    """One update of `agent` (a `ccfdm_code` agent) on `batch`, sampled at env step `env_step`."""
    a, b = agent, batch
    a.num_updates += 1
    # sample_cpc: random crops of obs, next_obs and an independent one of obs (the positive), in that order
    obs, next_obs, obs_pos = a.augment(b.obs), a.augment(b.next_obs), a.augment(b.obs)

    # conpute_intrinsic_reward: target encoder on obs and next_obs, current FDM
    with torch.no_grad():
        z_t = a.critic_target.encoder(obs)
        z_next = a.critic_target.encoder(next_obs)
        error = torch.sqrt(torch.sum((z_next - a.dynamics(z_t, b.action)) ** 2, dim=1))
        a.max_error = torch.maximum(a.max_error, error.max())
        a.max_extrinsic = torch.maximum(a.max_extrinsic, b.reward.max())
        r_i = (error / a.max_error * a.max_extrinsic).reshape(-1, 1)
        reward = b.reward + a.intrinsic_weight * math.exp(-a.intrinsic_decay * env_step) * r_i

    # update_critic
    with torch.no_grad():
        _, policy_action, log_pi, _ = a.actor(a.critic.encoder.trunk(next_obs))
        target_q1, target_q2 = a.critic_target(next_obs, policy_action)
        target_v = torch.min(target_q1, target_q2) - a.alpha.detach() * log_pi
        target_q = reward + b.discount * a.discount * target_v
    q1, q2 = a.critic(obs, b.action)
    critic_loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
    a.critic_opt.zero_grad()
    critic_loss.backward()
    a.critic_opt.step()

    # update_actor_and_alpha (detach_encoder=True on both the actor and the critic call)
    if a._due(a.actor_update_every):
        _, pi, log_pi, _ = a.actor(a.critic.encoder.trunk(obs).detach())
        actor_q1, actor_q2 = a.critic.q_from_conv(a.critic.encoder.trunk(obs).detach(), pi)
        actor_loss = (a.alpha.detach() * log_pi - torch.min(actor_q1, actor_q2)).mean()
        a.actor_opt.zero_grad()
        actor_loss.backward()
        a.actor_opt.step()
        a.alpha_opt.zero_grad()
        alpha_loss = (a.alpha * (-log_pi - a.target_entropy).detach()).mean()
        alpha_loss.backward()
        a.alpha_opt.step()

    if a._due(a.target_update_every):
        a.update_target()

    # update_cpc_v1
    if a._due(a.aux_update_every):
        z_t_a = a.critic.encoder(obs)
        predicted = a.dynamics(z_t_a, b.action)
        with torch.no_grad():
            key_next = a.critic_target.encoder(next_obs)
            key_pos = a.critic_target.encoder(obs_pos)
        loss_curl = info_nce(z_t_a, key_pos, a.W)
        loss_fdm = info_nce(predicted, key_next, a.W)
        total = (1 - a.curl_weight) * loss_fdm + a.curl_weight * loss_curl
        cpc_opt, encoder_opt = a.aux_opts  # (encoder + FDM + W), (encoder)
        encoder_opt.zero_grad()
        cpc_opt.zero_grad()
        total.backward()
        encoder_opt.step()
        cpc_opt.step()

"""The SAC core shared by the SAC-family agents of the suite (Haarnoja et al. 2018; CURL's pixel variant).

`SACAgent.update` is the SAC update, top to bottom:

    sample a batch, augment obs (M views) and next_obs (K views)    M = K = 1 but for DrQ
    the critic step on the Bellman error of both Q heads            `td_target` (Eq. 3-4), `critic_loss`
    every `actor_update_every`: the actor and temperature step,     `update_actor_and_alpha` (Eq. 5)
        on the conv of obs at the critic's new weights, detached
    every `target_update_every`: the EMA of the target critic       `update_target` (Q heads tau 0.01,
                                                                    encoder tau 0.05 in CURL's code)

Each equation is one method taking tensors. The agents with a representation loss, CURL (baselines/curl.py)
and CCFDM (ccfdm/agent.py), write their own update from these methods, top to bottom in their papers' order, on
`ccfdm.harness.representation.RepresentationAgent` (the loss's optimizers and schedule: the core holds SAC
alone); the others differ from the core in settings only (the augmentation, the observations, DrQ's K and M).

Passes are shared where the weights have not changed in between: the target encoder on next_obs is computed
once per update (for the TD target and, in CCFDM, the keys), and the conv of obs after the critic step once
for the actor and its Q (and, in CURL and CCFDM, the contrastive query). No tensor is read back to the host
during an update: metrics are returned as device tensors.
"""

from __future__ import annotations

import contextlib

import numpy as np
import torch
import torch.nn.functional as F

from ccfdm.harness.agent_schema import SACConfig
from ccfdm.harness.augment import AUGMENTATIONS, center_crop
from ccfdm.harness.nets import (
    Actor,
    ConvCompute,
    ConvTrunk,
    Critic,
    Head,
    Identity,
    gaussian_entropy,
    make_encoder,
    soft_update,
    weight_init,
)
from ccfdm.harness.replay import ONE_STEP


@contextlib.contextmanager
def frozen(module: torch.nn.Module):
    """No parameter gradients for `module` inside (the actor loss must not train the critic)."""
    flags = [(p, p.requires_grad) for p in module.parameters()]
    for p, _ in flags:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p, flag in flags:
            p.requires_grad_(flag)


class SACAgent:
    """SAC on pixels (or states) with the CURL architecture; the core the SAC agents build on (DrQ-v2, DDPG-style,
    meets the agent protocol without it: baselines/drqv2.py)."""

    replay_sample = ONE_STEP  # 1-step batches; the TD target applies gamma (ccfdm.harness.agent_interface)

    Config = SACConfig  # the typed settings this agent is built from (ccfdm.harness.agent_schema)

    # Every setting is in `config`, typed and checked before this runs; its values are the agent's YAML file
    # (ccfdm/config/agent/_sac_core.yaml and the agent's own), so nothing here has a default or re-checks a field.
    def __init__(self, obs_shape, action_shape, device, config: SACConfig):
        c = self.config = config
        self.name = c.name
        self.device = torch.device(device)
        self.obs_type = c.obs_type
        self.augmentation = c.augmentation
        self.crop_offsets = c.crop_offsets
        self.crop_size = crop_size = c.crop_size
        self.batch_size = c.batch_size
        self.discount = c.discount
        self.actor_update_every, self.target_update_every = c.actor_update_every, c.target_update_every
        self.critic_tau, self.encoder_tau = c.critic_tau, c.encoder_tau
        self.num_target_augs, self.num_q_augs = c.num_target_augs, c.num_q_augs
        self.target_entropy = -float(np.prod(action_shape))
        self.num_updates = 0

        # The network sees the crop (84) when frames are rendered larger (100) and cropped.
        self.crops = c.obs_type == "pixels" and obs_shape[-1] > crop_size
        net_obs_shape = (obs_shape[0], crop_size, crop_size) if self.crops else tuple(obs_shape)
        action_dim = int(np.prod(action_shape))

        def encoder():
            return make_encoder(c.obs_type, net_obs_shape, c.feature_dim, c.encoder_tanh)

        self.critic = Critic(encoder(), action_dim, c.hidden_dim)
        self.critic_target = Critic(encoder(), action_dim, c.hidden_dim)
        trunk = self.critic.encoder.trunk
        actor_head = (Head(trunk.out_dim, c.feature_dim, c.encoder_tanh) if c.obs_type == "pixels"
                      else Identity(trunk.out_dim))
        self.actor = Actor(actor_head, action_dim, c.hidden_dim, c.actor_log_std_min, c.actor_log_std_max,
                           c.tanh_log_det)
        for net in (self.critic, self.actor):
            net.apply(lambda m: weight_init(m, c.conv_init))
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic.to(self.device)
        self.critic_target.to(self.device)
        self.actor.to(self.device)
        self.log_alpha = torch.tensor(np.log(c.init_temperature), dtype=torch.float32, device=self.device,
                                      requires_grad=True)

        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.actor_lr, betas=c.actor_betas)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.critic_lr, betas=c.critic_betas)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=c.alpha_lr, betas=c.alpha_betas)

    def conv_trunks(self) -> list[torch.nn.Module]:
        """The online conv trunk (the critic's, the actor's too: tied), then the target's; none for states."""
        trunks = [self.critic.encoder.trunk, self.critic_target.encoder.trunk]
        return [t for t in trunks if isinstance(t, ConvTrunk)]

    def set_conv_compute(self, compute: ConvCompute) -> None:
        """How both conv trunks (online and target) run; call before the first update."""
        for trunk in self.conv_trunks():
            trunk.set_compute(compute)

    # ---- what the agents set ---------------------------------------------------------------------
    def augment(self, obs: torch.Tensor) -> torch.Tensor:
        """The training augmentation of the agent's config (random crop, shift, none)."""
        return AUGMENTATIONS[self.augmentation](obs, self.crop_size, self.crop_offsets)

    def extra_state(self) -> dict:
        """Agent state beyond networks and optimizers (e.g. running maxima), for checkpoints."""
        return {}

    def load_extra_state(self, state: dict) -> None:
        pass

    # ---- acting --------------------------------------------------------------------------------
    def _net_input(self, obs: torch.Tensor) -> torch.Tensor:
        return center_crop(obs, self.crop_size) if self.crops else obs

    def net_input(self, obs: torch.Tensor) -> torch.Tensor:
        return self._net_input(obs)

    def one_obs(self, obs: np.ndarray) -> torch.Tensor:
        """One environment observation as the network's input: a batch of 1, centre-cropped."""
        return self._net_input(torch.as_tensor(obs, device=self.device).unsqueeze(0))

    def one_action(self, action: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(action, dtype=torch.float32, device=self.device).unsqueeze(0)

    @torch.no_grad()
    def act(self, obs: np.ndarray, eval_mode: bool, env_step: int = 0) -> np.ndarray:
        """The mean action (tanh(mu)) in evaluation, a policy sample in training; centre crop."""
        mu, pi, _, _ = self.actor(self.critic.encoder.trunk(self.one_obs(obs)), sample=not eval_mode)
        return (mu if eval_mode else pi)[0].cpu().numpy()

    @torch.no_grad()
    def inspect(self, obs: np.ndarray) -> dict[str, float]:
        """Q1 and Q2 of the evaluation action tanh(mu), and the policy's (pre-tanh) entropy, for the viewer."""
        conv = self.critic.encoder.trunk(self.one_obs(obs))
        mu, _, _, log_std = self.actor(conv, sample=False)
        q1, q2 = self.critic.q_from_conv(conv, mu)
        return {"q1": float(q1), "q2": float(q2), "entropy": float(gaussian_entropy(log_std[0]))}

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    # ---- the update ----------------------------------------------------------------------------
    def update(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        """One SAC update (CURL's `CurlSacAgent.update` without its contrastive step): the critic, every
        `actor_update_every` the actor and temperature, every `target_update_every` the target EMA."""
        self.num_updates += 1
        batch = replay.sample(self.batch_size, self.device)
        obs = [self.augment(batch.obs) for _ in range(self.num_q_augs)]  # DrQ's M views of o (1 elsewhere)
        next_obs = [self.augment(batch.next_obs) for _ in range(self.num_target_augs)]  # DrQ's K views of o'
        metrics = {}

        # critic (Eq. 3-4): the TD target from the target critic on o', the Bellman error on the conv of o
        conv = [self.critic.encoder.trunk(o) for o in obs]
        with torch.no_grad():
            target_z_next = [self.critic_target.encoder(o) for o in next_obs]
        target_q = self.td_target_mean(batch.reward, batch.discount, next_obs, target_z_next)
        metrics.update(self.update_critic(conv, batch.action, target_q))

        # actor and temperature (Eq. 5) on the conv of o at the critic's new weights
        if self._due(self.actor_update_every):
            metrics.update(self.update_actor_and_alpha(self.conv_pass(obs[0], grad=False)))

        if self._due(self.target_update_every):
            self.update_target()
        metrics["batch_reward"] = batch.reward.mean()
        return metrics

    # ---- its equations and steps, on tensors -----------------------------------------------------
    def _due(self, every: int) -> bool:
        """Whether this update (the `num_updates`-th) runs a step taken every `every` updates: the 1st, 1 + every..."""
        return (self.num_updates - 1) % every == 0

    def conv_pass(self, obs: torch.Tensor, grad: bool) -> torch.Tensor:
        """The online conv trunk (the critic's, tied to the actor) on obs at the current weights."""
        with torch.set_grad_enabled(grad):
            return self.critic.encoder.trunk(obs)

    def td_target(self, reward, discount, next_obs, target_z_next) -> torch.Tensor:
        """Eq. 3-4: r + gamma * d * (min_i Q*_i(o', a') - alpha log pi(a'|o')), a' ~ pi(.|o'); `target_z_next` is
        the target encoder on next_obs."""
        _, next_action, log_pi, _ = self.actor(self.critic.encoder.trunk(next_obs))
        target_q1 = self.critic_target.Q1(target_z_next, next_action)
        target_q2 = self.critic_target.Q2(target_z_next, next_action)
        target_v = torch.min(target_q1, target_q2) - self.alpha.detach() * log_pi
        return reward + discount * self.discount * target_v

    def td_target_mean(self, reward, discount, next_obs: list[torch.Tensor],
                       target_z_next: list[torch.Tensor]) -> torch.Tensor:
        """The TD target (Eq. 3-4), averaged over the K augmented views of next_obs (DrQ; K = 1 elsewhere)."""
        with torch.no_grad():
            return torch.stack([self.td_target(reward, discount, o, z) for o, z in zip(next_obs, target_z_next)
                                ]).mean(0)

    def critic_loss(self, convs: list[torch.Tensor], action: torch.Tensor,
                    target_q: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Eq. 3-4's Bellman error of both Q heads, summed over the convs of the M augmented views of obs (DrQ;
        M = 1 elsewhere); with its metrics."""
        loss = 0.0
        for conv in convs:
            q1, q2 = self.critic.q_from_conv(conv, action)
            loss = loss + F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        return loss, {"critic_loss": loss.detach(), "q1": q1.detach().mean()}

    def actor_and_alpha_loss(self, conv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
        """Eq. 5: E[alpha log pi(a|o) - min_i Q_i(o, a)], conv detached (the actor never trains it); the
        temperature's: E[alpha (-log pi - target_entropy)]; with their metrics."""
        _, pi, log_pi, log_std = self.actor(conv.detach())
        with frozen(self.critic):
            q1, q2 = self.critic.q_from_conv(conv.detach(), pi)
        actor_loss = (self.alpha.detach() * log_pi - torch.min(q1, q2)).mean()
        alpha_loss = (self.alpha * (-log_pi - self.target_entropy).detach()).mean()
        entropy = gaussian_entropy(log_std)
        return actor_loss, alpha_loss, {"actor_loss": actor_loss.detach(), "alpha_loss": alpha_loss.detach(),
                                        "alpha": self.alpha.detach(), "entropy": entropy.mean().detach()}

    def update_critic(self, conv: list[torch.Tensor], action: torch.Tensor, target_q: torch.Tensor
                      ) -> dict[str, torch.Tensor]:
        """The critic's step (and its encoder's, through `conv`) on the Bellman error of Eq. 3-4."""
        critic_loss, metrics = self.critic_loss(conv, action, target_q)
        self._step(critic_loss, [self.critic_opt])
        return metrics

    def update_actor_and_alpha(self, conv: torch.Tensor) -> dict[str, torch.Tensor]:
        """Eq. 5's step of the actor, then the temperature's, from conv features the actor cannot train."""
        actor_loss, alpha_loss, metrics = self.actor_and_alpha_loss(conv.detach())
        self._step(actor_loss, [self.actor_opt])
        self._step(alpha_loss, [self.alpha_opt])
        return metrics

    def _step(self, loss: torch.Tensor, optimizers) -> None:
        """One backward of `loss`, then a step of each of `optimizers` (their gradients zeroed first)."""
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        loss.backward()
        for opt in optimizers:
            opt.step()

    def update_target(self) -> None:
        """The EMA of the target critic: its Q heads at `critic_tau`, its encoder (CURL's and CCFDM's key encoder)
        at `encoder_tau`."""
        soft_update(self.critic.Q1, self.critic_target.Q1, self.critic_tau)
        soft_update(self.critic.Q2, self.critic_target.Q2, self.critic_tau)
        soft_update(self.critic.encoder, self.critic_target.encoder, self.encoder_tau)

    # ---- checkpoints ---------------------------------------------------------------------------
    def modules(self) -> dict[str, torch.nn.Module]:
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"actor": self.actor_opt, "critic": self.critic_opt, "alpha": self.alpha_opt}

    def state_dict(self) -> dict:
        return {
            "name": self.name,
            "modules": {k: m.state_dict() for k, m in self.modules().items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()},
            "log_alpha": self.log_alpha.detach().clone(),
            "num_updates": self.num_updates,
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        if state.get("name") != self.name:
            raise ValueError(f"agent: checkpoint is of agent {state.get('name')!r}, config says {self.name!r}")
        for k, m in self.modules().items():
            m.load_state_dict(state["modules"][k])
        for k, o in self.optimizers().items():  # a networks-only state (final_agent.pt) has none
            if "optimizers" in state:
                o.load_state_dict(state["optimizers"][k])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        self.num_updates = int(state["num_updates"])
        self.load_extra_state(state["extra"])

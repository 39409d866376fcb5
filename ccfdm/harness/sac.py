"""The SAC core shared by every agent of the suite (Haarnoja et al. 2018; CURL's pixel variant).

One update is four named steps, in the order of its schedule (`update_schedule`):

    critic_step  Eq. 3-4, the Bellman error of both Q heads; the critic loss trains the encoder
    actor_step   Eq. 5 and the temperature, every `actor_update_every`, the conv detached
    aux_step     a representation loss on the encoder (CURL, CCFDM), every `aux_update_every`
    target_step  the EMA of the target critic, every `target_update_every` (Q heads tau 0.01,
                 encoder tau 0.05 in CURL's code)

    code       critic -> actor -> target -> aux      the CURL / CCFDM code's order
    aux_first  aux -> critic -> actor -> target      CCFDM's Algorithm 1
    merged     critic + aux in one backward -> actor on that conv pass -> target

Agents without an auxiliary loss run the same three steps under every schedule. Agents are small
deltas on this class and override only hooks:

- `augment(obs)`: the training augmentation (random crop, shift, none);
- `td_reward(ctx)`: the reward of the TD target (CCFDM adds its intrinsic reward here);
- `auxiliary_loss(ctx, conv)`: a representation loss on the critic encoder (CURL, CCFDM);
- `num_target_augs` / `num_q_augs`: DrQ's K and M.

Passes are shared where the weights have not changed in between: the target encoder on
next_obs is computed once per update (TD target and any hook), and the conv of obs after the
critic step is computed once for the actor, the actor's Q and the auxiliary query.
No tensor is read back to the host during an update: metrics are returned as device tensors.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F

from ccfdm.harness.agent_schema import SACConfig
from ccfdm.harness.augment import AUGMENTATIONS, center_crop
from ccfdm.harness.nets import (Actor, ConvCompute, ConvTrunk, Critic, Head, Identity, gaussian_entropy, make_encoder,
                                soft_update, weight_init)
from ccfdm.harness.replay import ONE_STEP, Batch



class Due(NamedTuple):
    """Which of the cadenced steps this update runs."""

    aux: bool
    actor: bool
    target: bool


@dataclass
class UpdateContext:
    """What one update computed, for the hooks to reuse instead of recomputing."""

    batch: Batch
    obs: list[torch.Tensor]  # M augmented views of obs (M = num_q_augs)
    next_obs: list[torch.Tensor]  # K augmented views of next_obs (K = num_target_augs)
    env_step: int
    update: int  # 1-based count of updates
    obs_conv: torch.Tensor | None = None  # critic trunk on obs[0] before the critic step (with grad)
    target_z_next: list[torch.Tensor] = field(default_factory=list)  # target encoder on next_obs views
    target_updated: bool = False  # True once this update's EMA step ran (target_z_next is then stale)
    extra: dict[str, torch.Tensor] = field(default_factory=dict)  # agent-specific views (e.g. CURL's positive)
    metrics: dict[str, torch.Tensor] = field(default_factory=dict)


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
    """SAC on pixels (or states) with the CURL architecture; the base of every agent."""

    uses_aux = False  # agents with an auxiliary loss set this
    replay_sample = ONE_STEP  # 1-step batches; the TD target applies gamma (ccfdm.harness.agent_protocol)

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
        self.aux_update_every, self.update_schedule = c.aux_update_every, c.update_schedule
        self.double_encoder_step = c.double_encoder_step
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
        self.aux_lr = c.aux_lr
        self.aux_opts: list[torch.optim.Optimizer] = []

    def conv_trunks(self) -> list[torch.nn.Module]:
        """The online conv trunk (the critic's, the actor's too: tied), then the target's; none for states."""
        trunks = [self.critic.encoder.trunk, self.critic_target.encoder.trunk]
        return [t for t in trunks if isinstance(t, ConvTrunk)]

    def set_conv_compute(self, compute: ConvCompute) -> None:
        """How both conv trunks (online and target) run; call before the first update."""
        for trunk in self.conv_trunks():
            trunk.set_compute(compute)

    # ---- hooks ---------------------------------------------------------------------------------
    def augment(self, obs: torch.Tensor) -> torch.Tensor:
        return AUGMENTATIONS[self.augmentation](obs, self.crop_size, self.crop_offsets)

    def td_reward(self, ctx: UpdateContext) -> torch.Tensor:
        """The reward inside the TD target; extrinsic here (CCFDM adds curiosity)."""
        return ctx.batch.reward

    def auxiliary_loss(self, ctx: UpdateContext, conv: torch.Tensor) -> torch.Tensor:
        """A representation loss on the critic encoder; `conv` is trunk(ctx.obs[0]) with grad."""
        raise NotImplementedError

    def build_aux_optimizer(self, aux_params) -> None:
        """Optimizers of the auxiliary loss. Sequential schedules step the encoder with them (as CURL's
        code); `double_encoder_step` adds CURL's second Adam on the encoder (faithful mode). Under
        `merged` the critic's optimizer steps the encoder once for both losses."""
        encoder_params = list(self.critic.encoder.parameters())
        merged = self.update_schedule == "merged"
        params = list(aux_params) + ([] if merged else encoder_params)
        self.aux_opts = [torch.optim.Adam(params, lr=self.aux_lr)]
        if self.double_encoder_step and not merged:
            self.aux_opts.append(torch.optim.Adam(encoder_params, lr=self.aux_lr))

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
    def _due(self, every: int) -> bool:
        return (self.num_updates - 1) % every == 0

    def td_target(self, reward, discount, next_obs, target_z_next) -> torch.Tensor:
        """Eq. 3-4: r + gamma * d * (min_i Q*_i(o', a') - alpha log pi(a'|o')), a' ~ pi(.|o')."""
        _, next_action, log_pi, _ = self.actor(self.critic.encoder.trunk(next_obs))
        target_q1 = self.critic_target.Q1(target_z_next, next_action)
        target_q2 = self.critic_target.Q2(target_z_next, next_action)
        target_v = torch.min(target_q1, target_q2) - self.alpha.detach() * log_pi
        return reward + discount * self.discount * target_v

    def td_target_mean(self, ctx: UpdateContext, reward: torch.Tensor) -> torch.Tensor:
        """The TD target, averaged over the K augmented views of next_obs (DrQ; K = 1 elsewhere)."""
        with torch.no_grad():
            return torch.stack([
                self.td_target(reward, ctx.batch.discount, v, z) for v, z in zip(ctx.next_obs, ctx.target_z_next)
            ]).mean(0)

    def critic_loss(self, ctx: UpdateContext, convs: list[torch.Tensor], target_q: torch.Tensor) -> torch.Tensor:
        """Bellman error of both Q heads, summed over the M augmented views of obs (DrQ)."""
        loss = 0.0
        for conv in convs:
            q1, q2 = self.critic.q_from_conv(conv, ctx.batch.action)
            loss = loss + F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        ctx.metrics.update(critic_loss=loss.detach(), q1=q1.detach().mean())
        return loss

    def actor_and_alpha_loss(self, ctx: UpdateContext, conv: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Eq. 5: E[alpha log pi(a|o) - min_i Q_i(o, a)], conv detached (the actor never trains it);
        temperature: E[alpha (-log pi - target_entropy)]."""
        _, pi, log_pi, log_std = self.actor(conv.detach())
        with frozen(self.critic):
            q1, q2 = self.critic.q_from_conv(conv.detach(), pi)
        actor_loss = (self.alpha.detach() * log_pi - torch.min(q1, q2)).mean()
        alpha_loss = (self.alpha * (-log_pi - self.target_entropy).detach()).mean()
        entropy = gaussian_entropy(log_std)
        ctx.metrics.update(
            actor_loss=actor_loss.detach(), alpha_loss=alpha_loss.detach(),
            alpha=self.alpha.detach(), entropy=entropy.mean().detach(),
        )
        return actor_loss, alpha_loss

    def _step(self, loss: torch.Tensor, optimizers) -> None:
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        loss.backward()
        for opt in optimizers:
            opt.step()

    def update_target(self) -> None:
        soft_update(self.critic.Q1, self.critic_target.Q1, self.critic_tau)
        soft_update(self.critic.Q2, self.critic_target.Q2, self.critic_tau)
        soft_update(self.critic.encoder, self.critic_target.encoder, self.encoder_tau)

    def make_context(self, batch: Batch, env_step: int) -> UpdateContext:
        return UpdateContext(
            batch=batch,
            obs=[self.augment(batch.obs) for _ in range(self.num_q_augs)],
            next_obs=[self.augment(batch.next_obs) for _ in range(self.num_target_augs)],
            env_step=env_step,
            update=self.num_updates,
        )

    def update(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        self.num_updates += 1
        ctx = self.make_context(replay.sample(self.batch_size, self.device), env_step)
        return self.update_from_context(ctx)

    # ---- the four steps --------------------------------------------------------------------------
    def obs_convs(self, ctx: UpdateContext, grad: bool = True) -> list[torch.Tensor]:
        """The online conv trunk on the M augmented views of obs, at the current weights."""
        with torch.set_grad_enabled(grad):
            return [self.critic.encoder.trunk(v) for v in ctx.obs]

    def critic_step(self, ctx: UpdateContext, convs: list[torch.Tensor], target_q: torch.Tensor,
                    aux_loss: torch.Tensor | None = None) -> None:
        """Eq. 3-4 on the critic (and its encoder); `aux_loss` joins the same backward (merged)."""
        loss = self.critic_loss(ctx, convs, target_q)
        if aux_loss is None:
            self._step(loss, [self.critic_opt])
        else:
            self._step(loss + aux_loss, [self.critic_opt, *self.aux_opts])

    def actor_step(self, ctx: UpdateContext, conv: torch.Tensor) -> None:
        """Eq. 5 on the actor, then the temperature, from conv features the actor cannot train."""
        actor_loss, alpha_loss = self.actor_and_alpha_loss(ctx, conv.detach())
        self._step(actor_loss, [self.actor_opt])
        self._step(alpha_loss, [self.alpha_opt])

    def aux_step(self, ctx: UpdateContext, conv: torch.Tensor) -> None:
        """The auxiliary loss on its own optimizers (the encoder among them: sequential schedules)."""
        self._step(self.auxiliary_loss(ctx, conv), self.aux_opts)

    def target_step(self, ctx: UpdateContext) -> None:
        """The EMA of the target critic (and so of the contrastive key encoder)."""
        self.update_target()
        ctx.target_updated = True

    # ---- the schedules -----------------------------------------------------------------------------
    def update_from_context(self, ctx: UpdateContext) -> dict[str, torch.Tensor]:
        """One update: the shared first passes, then the steps in the order of the schedule."""
        # The conv of obs before any step, with grad: the critic's input and, detached, what the
        # TD-target hooks (curiosity) read. The target encoder on next_obs serves every step until
        # target_step moves it.
        convs = self.obs_convs(ctx)
        ctx.obs_conv = convs[0]
        with torch.no_grad():
            ctx.target_z_next = [self.critic_target.encoder(v) for v in ctx.next_obs]
            reward = self.td_reward(ctx)
        due = Due(aux=self.uses_aux and self._due(self.aux_update_every),
                  actor=self._due(self.actor_update_every), target=self._due(self.target_update_every))
        {"code": self.schedule_code, "aux_first": self.schedule_aux_first, "merged": self.schedule_merged}[
            self.update_schedule](ctx, convs, reward, due)
        ctx.metrics["batch_reward"] = ctx.batch.reward.mean()
        return ctx.metrics

    def schedule_code(self, ctx, convs, reward, due: Due) -> None:
        """critic -> actor -> target -> aux, the CURL / CCFDM code's order. One conv pass of obs after
        the critic step serves the actor (detached) and the auxiliary query (with grad)."""
        self.critic_step(ctx, convs, self.td_target_mean(ctx, reward))
        conv = self.obs_convs(ctx, grad=due.aux)[0] if due.actor or due.aux else None
        if due.actor:
            self.actor_step(ctx, conv)
        if due.target:
            self.target_step(ctx)
        if due.aux:
            self.aux_step(ctx, conv)

    def schedule_aux_first(self, ctx, convs, reward, due: Due) -> None:
        """aux -> critic -> actor -> target, CCFDM's Algorithm 1 (lines 5-11): the intrinsic reward
        from the features before any step, the contrastive step, then the RL step at the new weights."""
        if due.aux:
            self.aux_step(ctx, convs[0])
            convs = self.obs_convs(ctx)  # the encoder moved: the critic reads a new pass
        self.critic_step(ctx, convs, self.td_target_mean(ctx, reward))
        if due.actor:
            self.actor_step(ctx, self.obs_convs(ctx, grad=False)[0])
        if due.target:
            self.target_step(ctx)

    def schedule_merged(self, ctx, convs, reward, due: Due) -> None:
        """critic + aux in one backward through one conv pass ("updates the query encoder, action
        embedding and FDM simultaneously"); the actor reads that same pass, detached."""
        aux_loss = self.auxiliary_loss(ctx, convs[0]) if due.aux else None
        self.critic_step(ctx, convs, self.td_target_mean(ctx, reward), aux_loss=aux_loss)
        if due.actor:
            self.actor_step(ctx, convs[0])
        if due.target:
            self.target_step(ctx)

    # ---- checkpoints ---------------------------------------------------------------------------
    def modules(self) -> dict[str, torch.nn.Module]:
        return {"actor": self.actor, "critic": self.critic, "critic_target": self.critic_target}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        opts = {"actor": self.actor_opt, "critic": self.critic_opt, "alpha": self.alpha_opt}
        opts.update({f"aux{i}": opt for i, opt in enumerate(self.aux_opts)})
        return opts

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

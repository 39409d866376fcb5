"""DrQ-v2: Mastering Visual Continuous Control (Yarats, Fergus, Lazaric & Pinto, ICLR 2022), as
facebookresearch/drqv2 runs it (drqv2.py, utils.py, cfgs/; commit c0c650b).

Not SAC: a deterministic actor explored with Gaussian noise whose scale follows a schedule (DDPG), clipped
double Q on n-step returns (the replay folds them: `replay_sample`), random shifts by grid_sample, one encoder
trained by the critic alone. `update` reads as the official `update`, `update_critic` and `update_actor`; each
equation is one function. What differs from the official code: docs/presets.md, "DrQ-v2".
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from torch import distributions as pyd
from torch.distributions.utils import _standard_normal

from ccfdm.harness.agent_schema import AgentConfig, above, at_least, one_of, within
from ccfdm.harness.nets import ConvCompute, ConvTrunk, weight_init
from ccfdm.harness.replay import ReplaySample

# `schedule` (utils.py), `RandomShiftsAug` (drqv2.py) and `TruncatedNormal` (utils.py) are copied from
# facebookresearch/drqv2 (commit c0c650b) under the MIT licence, with names and layout changed; its notice:
#
# MIT License
#
# Copyright (c) Facebook, Inc. and its affiliates.
#
# Permission is hereby granted, free of charge, to any person obtaining a copy
# of this software and associated documentation files (the "Software"), to deal
# in the Software without restriction, including without limitation the rights
# to use, copy, modify, merge, publish, distribute, sublicense, and/or sell
# copies of the Software, and to permit persons to whom the Software is
# furnished to do so, subject to the following conditions:
#
# The above copyright notice and this permission notice shall be included in all
# copies or substantial portions of the Software.
#
# THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR
# IMPLIED, INCLUDING BUT NOT LIMITED TO THE WARRANTIES OF MERCHANTABILITY,
# FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
# AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER
# LIABILITY, WHETHER IN AN ACTION OF CONTRACT, TORT OR OTHERWISE, ARISING FROM,
# OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS IN THE
# SOFTWARE.
_LINEAR = re.compile(r"linear\((.+),(.+),(.+)\)")
_STEP_LINEAR = re.compile(r"step_linear\((.+),(.+),(.+),(.+),(.+)\)")


def schedule(schdl: str, step: int) -> float:
    """The exploration stddev at agent step `step`: a constant, linear(init, final, duration) or
    step_linear(init, final1, duration1, final2, duration2) (utils.schedule)."""
    try:
        return float(schdl)
    except ValueError:
        match = _LINEAR.match(schdl)
        if match:
            init, final, duration = [float(g) for g in match.groups()]
            mix = np.clip(step / duration, 0.0, 1.0)
            return (1.0 - mix) * init + mix * final
        match = _STEP_LINEAR.match(schdl)
        if match:
            init, final1, duration1, final2, duration2 = [float(g) for g in match.groups()]
            if step <= duration1:
                mix = np.clip(step / duration1, 0.0, 1.0)
                return (1.0 - mix) * init + mix * final1
            mix = np.clip((step - duration1) / duration2, 0.0, 1.0)
            return (1.0 - mix) * final1 + mix * final2
    raise ValueError(f"agent.stddev_schedule: {schdl!r} is not a number, linear(a,b,n) or step_linear(a,b,n,c,m)")


@dataclass
class DrQV2Config(AgentConfig):
    """DrQ-v2's settings (values and sources: ccfdm/config/agent/drqv2.yaml)."""

    obs_type: str = one_of("pixels")
    render_size: int = at_least(1)
    crop_size: int = at_least(1)  # frames are not cropped: must equal render_size
    augmentation: str = one_of("shift")
    aug_pad: int = at_least(0)
    action_repeat: int = at_least(1)  # the agent's own protocol; the run's action_repeat must match it
    num_expl_steps: int = at_least(0)  # agent steps of uniform actions (and the trainer's warm-up)
    batch_size: int = at_least(1)
    nstep: int = at_least(1)
    discount: float = within(0, 1, low_open=False)
    lr: float = above(0)
    feature_dim: int = at_least(1)
    hidden_dim: int = at_least(1)
    critic_target_tau: float = within(0, 1)
    update_every_steps: int = at_least(1)
    stddev_schedule: str = field()  # a number, linear(...) or step_linear(...): checked by parsing it
    stddev_clip: float = above(0)

    def check(self) -> None:
        super().check()
        schedule(self.stddev_schedule, 0)
        if self.crop_size != self.render_size:
            raise ValueError(f"agent.crop_size: {self.crop_size} must equal agent.render_size {self.render_size} "
                             "(DrQ-v2 shifts whole frames, it does not crop)")


# Copied from facebookresearch/drqv2's drqv2.py under the MIT licence (its notice: above `schedule`).
class RandomShiftsAug(nn.Module):
    """Replicate-pad by `pad`, then a shift of 0..2 pad pixels per sample by bilinear grid_sample (drqv2.py)."""

    def __init__(self, pad: int):
        super().__init__()
        self.pad = pad

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        n, c, h, w = x.size()
        assert h == w
        padding = tuple([self.pad] * 4)
        x = F.pad(x, padding, "replicate")
        eps = 1.0 / (h + 2 * self.pad)
        arange = torch.linspace(-1.0 + eps, 1.0 - eps, h + 2 * self.pad, device=x.device, dtype=x.dtype)[:h]
        arange = arange.unsqueeze(0).repeat(h, 1).unsqueeze(2)
        base_grid = torch.cat([arange, arange.transpose(1, 0)], dim=2)
        base_grid = base_grid.unsqueeze(0).repeat(n, 1, 1, 1)
        shift = torch.randint(0, 2 * self.pad + 1, size=(n, 1, 1, 2), device=x.device, dtype=x.dtype)
        shift *= 2.0 / (h + 2 * self.pad)
        grid = base_grid + shift
        return F.grid_sample(x, grid, padding_mode="zeros", align_corners=False)


# Copied from facebookresearch/drqv2's utils.py under the MIT licence (its notice: above `schedule`).
class TruncatedNormal(pyd.Normal):
    """N(mu, std) whose samples are clamped to (-1, 1) with a straight-through gradient (utils.TruncatedNormal)."""

    def __init__(self, loc, scale, low=-1.0, high=1.0, eps=1e-6):
        super().__init__(loc, scale, validate_args=False)
        self.low, self.high, self.eps = low, high, eps

    def _clamp(self, x):
        clamped_x = torch.clamp(x, self.low + self.eps, self.high - self.eps)
        return x - x.detach() + clamped_x.detach()

    def sample(self, clip=None, sample_shape=()):
        shape = self._extended_shape(torch.Size(sample_shape))
        eps = _standard_normal(shape, dtype=self.loc.dtype, device=self.loc.device)
        eps *= self.scale
        if clip is not None:
            eps = torch.clamp(eps, -clip, clip)
        return self._clamp(self.loc + eps)


class Actor(nn.Module):
    """Linear -> LayerNorm -> tanh over the conv features, then an MLP to tanh(mu); the policy is
    TruncatedNormal(mu, stddev), stddev from the schedule."""

    def __init__(self, repr_dim, action_dim, feature_dim, hidden_dim):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(repr_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())
        self.policy = nn.Sequential(nn.Linear(feature_dim, hidden_dim), nn.ReLU(inplace=True),
                                    nn.Linear(hidden_dim, hidden_dim), nn.ReLU(inplace=True),
                                    nn.Linear(hidden_dim, action_dim))

    def forward(self, obs, std):
        mu = torch.tanh(self.policy(self.trunk(obs)))
        return TruncatedNormal(mu, torch.ones_like(mu) * std)


class Critic(nn.Module):
    """Its own Linear -> LayerNorm -> tanh over the conv features, then two Q MLPs on (feature, action)."""

    def __init__(self, repr_dim, action_dim, feature_dim, hidden_dim):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(repr_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())

        def q():
            return nn.Sequential(nn.Linear(feature_dim + action_dim, hidden_dim), nn.ReLU(inplace=True),
                                 nn.Linear(hidden_dim, hidden_dim), nn.ReLU(inplace=True), nn.Linear(hidden_dim, 1))

        self.Q1, self.Q2 = q(), q()

    def forward(self, obs, action):
        h_action = torch.cat([self.trunk(obs), action], dim=-1)
        return self.Q1(h_action), self.Q2(h_action)


@torch.no_grad()
def soft_update_params(net: nn.Module, target_net: nn.Module, tau: float) -> None:
    """theta' <- tau theta + (1 - tau) theta', written as utils.soft_update_params (its rounding)."""
    for param, target_param in zip(net.parameters(), target_net.parameters()):
        target_param.data.copy_(tau * param.data + (1 - tau) * target_param.data)


def td_target(critic_target: Critic, reward, discount, next_obs, next_action) -> torch.Tensor:
    """The n-step target (paper Sec. 3.2): y = sum_i gamma^i r_{t+i} + gamma^n min_k Q'_k(h_{t+n}, a_{t+n}); the
    replay folds the sum and gamma^n (`discount`), a_{t+n} = clip(mu(h_{t+n}) + clip(eps, -c, c))."""
    target_q1, target_q2 = critic_target(next_obs, next_action)
    return reward + discount * torch.min(target_q1, target_q2)


def critic_loss(q1, q2, target_q) -> torch.Tensor:
    """The clipped double-Q critic loss (paper Sec. 3.2): (Q_1 - y)^2 + (Q_2 - y)^2, batch means."""
    return F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)


def actor_loss(q1, q2) -> torch.Tensor:
    """The DDPG actor loss (paper Sec. 3.2): -E[min_k Q_k(h_t, a_t)], a_t = clip(mu(h_t) + clip(eps, -c, c))."""
    return -torch.min(q1, q2).mean()


class DrQV2Agent:
    """DrQ-v2 (drqv2.py's DrQV2Agent) behind the harness's agent protocol (ccfdm.harness.agent_interface)."""

    Config = DrQV2Config
    crops = False  # the network sees the whole frame

    def __init__(self, obs_shape, action_shape, device, config: DrQV2Config):
        c = self.config = config
        self.name, self.obs_type, self.batch_size = c.name, c.obs_type, c.batch_size
        self.device = torch.device(device)
        self.action_repeat = c.action_repeat
        self.critic_target_tau = c.critic_target_tau
        self.update_every_steps = c.update_every_steps
        self.num_expl_steps = c.num_expl_steps
        self.stddev_schedule, self.stddev_clip = c.stddev_schedule, c.stddev_clip
        self.replay_sample = ReplaySample(nstep=c.nstep, discount=c.discount)  # the replay folds n steps
        self.num_updates = 0
        action_dim = int(np.prod(action_shape))

        # models, in the official order (the initialisations draw from one generator)
        self.encoder = ConvTrunk(tuple(obs_shape), centred=True).to(self.device)
        self.encoder.apply(lambda m: weight_init(m, "orthogonal"))
        repr_dim = self.encoder.out_dim

        def built(net: nn.Module) -> nn.Module:
            net.apply(lambda m: weight_init(m, "orthogonal"))
            return net.to(self.device)

        self.actor = built(Actor(repr_dim, action_dim, c.feature_dim, c.hidden_dim))
        self.critic = built(Critic(repr_dim, action_dim, c.feature_dim, c.hidden_dim))
        self.critic_target = built(Critic(repr_dim, action_dim, c.feature_dim, c.hidden_dim))
        self.critic_target.load_state_dict(self.critic.state_dict())

        # optimizers
        self.encoder_opt = torch.optim.Adam(self.encoder.parameters(), lr=c.lr)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c.lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=c.lr)

        # data augmentation
        self.aug = RandomShiftsAug(pad=c.aug_pad)

    # ---- the conv trunk ----------------------------------------------------------------------------
    def conv_trunks(self) -> list[torch.nn.Module]:
        return [self.encoder]  # no target encoder: the target critic reads the online encoder's features

    def set_conv_compute(self, compute: ConvCompute) -> None:
        self.encoder.set_compute(compute)

    def net_input(self, obs: torch.Tensor) -> torch.Tensor:
        return obs

    # ---- acting ------------------------------------------------------------------------------------
    def stddev(self, step: int) -> float:
        return schedule(self.stddev_schedule, step)

    @torch.no_grad()
    def act(self, obs: np.ndarray, eval_mode: bool, env_step: int = 0) -> np.ndarray:
        """The mean in evaluation; in training a sample of TruncatedNormal(mu, stddev(step)), uniform for the
        first num_expl_steps agent steps."""
        step = env_step // self.action_repeat
        obs = self.encoder(torch.as_tensor(obs, device=self.device).unsqueeze(0))
        dist = self.actor(obs, self.stddev(step))
        if eval_mode:
            action = dist.mean
        else:
            action = dist.sample(clip=None)
            if step < self.num_expl_steps:
                action.uniform_(-1.0, 1.0)
        return action.cpu().numpy()[0]

    @torch.no_grad()
    def inspect(self, obs: np.ndarray) -> dict[str, float]:
        """Q1 and Q2 of the evaluation action (the policy has no entropy of its own: its stddev is scheduled)."""
        h = self.encoder(torch.as_tensor(obs, device=self.device).unsqueeze(0))
        q1, q2 = self.critic(h, self.actor(h, 1.0).mean)
        return {"q1": float(q1), "q2": float(q2)}

    # ---- the update (drqv2.py: update, update_critic, update_actor) ----------------------------------
    def update(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        metrics = dict()
        step = env_step // self.action_repeat
        if step % self.update_every_steps != 0:
            return metrics
        self.num_updates += 1

        obs, action, reward, discount, next_obs = replay.sample(self.batch_size, self.device, self.replay_sample)

        # augment
        obs = self.aug(obs.float())
        next_obs = self.aug(next_obs.float())
        # encode
        obs = self.encoder(obs)
        with torch.no_grad():
            next_obs = self.encoder(next_obs)

        metrics["batch_reward"] = reward.mean()

        # update critic
        metrics.update(self.update_critic(obs, action, reward, discount, next_obs, step))

        # update actor
        metrics.update(self.update_actor(obs.detach(), step))

        # update critic target
        soft_update_params(self.critic, self.critic_target, self.critic_target_tau)

        return metrics

    def update_critic(self, obs, action, reward, discount, next_obs, step) -> dict[str, torch.Tensor]:
        with torch.no_grad():
            dist = self.actor(next_obs, self.stddev(step))
            next_action = dist.sample(clip=self.stddev_clip)
            target_q = td_target(self.critic_target, reward, discount, next_obs, next_action)

        q1, q2 = self.critic(obs, action)
        loss = critic_loss(q1, q2, target_q)

        # optimize encoder and critic
        self.encoder_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        self.encoder_opt.step()

        return {"critic_target_q": target_q.mean(), "critic_q1": q1.detach().mean(), "critic_q2": q2.detach().mean(),
                "critic_loss": loss.detach()}

    def update_actor(self, obs, step) -> dict[str, torch.Tensor]:
        dist = self.actor(obs, self.stddev(step))
        action = dist.sample(clip=self.stddev_clip)
        log_prob = dist.log_prob(action).sum(-1, keepdim=True)
        q1, q2 = self.critic(obs, action)
        loss = actor_loss(q1, q2)

        # optimize actor
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()

        return {"actor_loss": loss.detach(), "actor_logprob": log_prob.detach().mean(),
                "actor_ent": dist.entropy().sum(dim=-1).mean().detach()}

    # ---- checkpoints ---------------------------------------------------------------------------------
    def modules(self) -> dict[str, torch.nn.Module]:
        return {"encoder": self.encoder, "actor": self.actor, "critic": self.critic,
                "critic_target": self.critic_target}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"encoder": self.encoder_opt, "actor": self.actor_opt, "critic": self.critic_opt}

    def state_dict(self) -> dict:
        return {
            "name": self.name,
            "modules": {k: m.state_dict() for k, m in self.modules().items()},
            "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()},
            "num_updates": self.num_updates,
        }

    def load_state_dict(self, state: dict) -> None:
        if state.get("name") != self.name:
            raise ValueError(f"agent: checkpoint is of agent {state.get('name')!r}, config says {self.name!r}")
        for k, m in self.modules().items():
            m.load_state_dict(state["modules"][k])
        if "optimizers" in state:  # a networks-only state (final_agent.pt) has none
            for k, o in self.optimizers().items():
                o.load_state_dict(state["optimizers"][k])
        self.num_updates = int(state["num_updates"])

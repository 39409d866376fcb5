"""CCFDM: Curiosity Contrastive Forward Dynamics Model (Nguyen et al., IROS 2021), on the SAC core.

The five modules of the paper (Section IV, Fig. 2, Algorithm 1):
    query encoder  f_q  the critic's encoder (trained by the critic and the contrastive loss)
    key encoder    f_k  its momentum (EMA) copy: the target critic's encoder
    action embed.  h    MLP  a -> a_e
    forward model  g    MLP  concat(q, a_e) -> q'  (the predicted next-observation feature)
    curiosity           no parameters: the FDM prediction error as an intrinsic reward

Relative to the SAC core: an auxiliary InfoNCE loss (Eq. 6) between q' = g(q, h(a)) and the keys
k' = f_k(o'), and a curiosity reward (Eq. 9) added to the reward of the TD target only
(evaluation and logged returns stay extrinsic). Two presets (docs/presets.md):
`ccfdm` follows the paper, `ccfdm_code` the official code (thanhkaist/CCFDM1).

The no-FDM ablation (`fdm=false`) has no h and g at all, hence no prediction error and no curiosity (the
config refuses curiosity without an FDM): what is left is CURL's contrast of q with the key of o itself,
with the preset's other settings (docs/presets.md "The no-FDM ablation"). The settings only the FDM reads
(`FDM_SETTINGS`) are then left out of its config, so its recorded config.yaml holds none that has no effect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ccfdm.harness.agent_schema import SACConfig, at_least, one_of, within
from ccfdm.harness.losses import info_nce, similarity_logits
from ccfdm.harness.nets import mlp, weight_init
from ccfdm.harness.sac import SACAgent, UpdateContext

SIMILARITIES = ("bilinear", "dot")
FDM_INITS = ("orthogonal", "torch_default")
CURIOSITY_ERRORS = ("l2", "cosine")
# Read only through the forward model (the FDM loss, its CURL share, the curiosity reward, the viewer's FDM
# error): set with agent.fdm=true, left out with agent.fdm=false (the no-FDM ablation deletes them).
FDM_SETTINGS = ("intrinsic_weight", "intrinsic_decay", "curiosity_error", "curiosity_query", "curl_weight",
                "fdm_hidden_dim", "fdm_hidden_layers", "fdm_init")


def fdm_prediction_error(predicted: torch.Tensor, key: torch.Tensor, measure: str = "l2") -> torch.Tensor:
    """The FDM prediction error per sample, [B, 1]: ||q' - k'||_2 (official code) or 1 - cos(q', k')."""
    if measure == "l2":
        return torch.linalg.vector_norm(predicted - key, dim=1, keepdim=True)
    return 1.0 - F.cosine_similarity(predicted, key, dim=1).unsqueeze(1)


def curiosity_reward(error, max_error, max_extrinsic, env_step: int, weight: float, decay: float) -> torch.Tensor:
    """Eq. 9, curiosity reward: r_i = C e^{-gamma t} x error x r_e^max / r_i^max.

    `error` is the FDM prediction error (the paper writes sim(q, k) but rewards dis-similarity; the
    official code uses the L2 error), t the env step, and the maxima running over training."""
    return weight * math.exp(-decay * env_step) * error / max_error * max_extrinsic


class ForwardDynamics(nn.Module):
    """h (action embedding) and g (forward model): q' = g(concat(q, h(a)))."""

    def __init__(self, feature_dim: int, action_dim: int, hidden_dim: int, hidden_layers: int):
        super().__init__()
        self.action_embedding = mlp(action_dim, hidden_dim, feature_dim, depth=hidden_layers)
        self.forward_model = mlp(2 * feature_dim, hidden_dim, feature_dim, depth=hidden_layers)

    def forward(self, q: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.forward_model(torch.cat([q, self.action_embedding(action)], dim=1))


@dataclass
class CCFDMConfig(SACConfig):
    """CCFDM's settings on top of the SAC core's (values and sources: ccfdm/config/agent/ccfdm.yaml)."""

    similarity: str = one_of(*SIMILARITIES)
    fdm: bool = field()
    curiosity: bool = field()
    # FDM_SETTINGS: None (left out) without the FDM
    intrinsic_weight: Optional[float] = at_least(0, optional=True)  # C
    intrinsic_decay: Optional[float] = at_least(0, optional=True)  # gamma, per env step
    curiosity_error: Optional[str] = one_of(*CURIOSITY_ERRORS, optional=True)
    curiosity_query: Optional[str] = one_of("online", "target", optional=True)
    curl_weight: Optional[float] = within(0, 1, low_open=False, optional=True)
    fdm_hidden_dim: Optional[int] = at_least(1, optional=True)
    fdm_hidden_layers: Optional[int] = at_least(1, optional=True)
    fdm_init: Optional[str] = one_of(*FDM_INITS, optional=True)

    def check(self) -> None:
        super().check()
        if self.obs_type != "pixels":
            raise ValueError("agent.obs_type: CCFDM learns a pixel encoder; use pixels")
        if self.curiosity and not self.fdm:
            raise ValueError("agent.curiosity: needs agent.fdm=true (the intrinsic reward is the FDM's prediction "
                             "error); the no-FDM ablation sets agent.curiosity=false too")
        for name in FDM_SETTINGS:
            value = getattr(self, name)
            if self.fdm and value is None:
                raise ValueError(f"agent.{name}: needed with agent.fdm=true")
            if not self.fdm and value is not None:
                raise ValueError(f"agent.{name}: has no effect without the FDM (agent.fdm=false); leave it out "
                                 f"(~agent.{name}), as the no-FDM ablation does")


class CCFDMAgent(SACAgent):
    uses_aux = True
    Config = CCFDMConfig

    def __init__(self, obs_shape, action_shape, device, config: CCFDMConfig):
        super().__init__(obs_shape, action_shape, device, config)
        c = config
        self.similarity, self.fdm, self.curiosity = c.similarity, c.fdm, c.curiosity
        self.intrinsic_weight, self.intrinsic_decay = c.intrinsic_weight, c.intrinsic_decay
        self.curiosity_error, self.curiosity_query = c.curiosity_error, c.curiosity_query
        self.curl_weight = c.curl_weight
        z = self.critic.encoder.out_dim
        action_dim = int(np.prod(action_shape))
        self.dynamics = None  # no FDM: no h, g (and no curiosity, which is its prediction error)
        if c.fdm:
            self.dynamics = ForwardDynamics(z, action_dim, c.fdm_hidden_dim, c.fdm_hidden_layers).to(self.device)
            if c.fdm_init == "orthogonal":  # as every other Linear of the suite
                self.dynamics.apply(weight_init)
            # "torch_default": PyTorch's own Linear init, as the official code (it never applies weight_init to h, g)
        # CURL's init of W: U[0, 1); one W shared by the FDM and CURL terms (official code).
        self.W = nn.Parameter(torch.rand(z, z, device=self.device)) if c.similarity == "bilinear" else None
        fdm_params = list(self.dynamics.parameters()) if self.dynamics is not None else []
        self.build_aux_optimizer(fdm_params + ([self.W] if self.W is not None else []))
        # Running maxima of Eq. 9, on the device (no host sync): r_i^max init 1e-6, r_e^max init 1.
        self.max_error = torch.tensor(1e-6, device=self.device)
        self.max_extrinsic = torch.tensor(1.0, device=self.device)

    # ---- views ---------------------------------------------------------------------------------
    def make_context(self, batch, env_step):
        ctx = super().make_context(batch, env_step)
        if not self.fdm or self.curl_weight > 0:
            ctx.extra["obs_pos"] = self.augment(batch.obs)  # CURL's positive: an independent crop of obs
        return ctx

    def next_keys(self, ctx: UpdateContext) -> torch.Tensor:
        """k' = f_k(o'): shared with the TD target unless the EMA step has moved f_k since."""
        if ctx.target_updated:
            with torch.no_grad():
                return self.critic_target.encoder(ctx.next_obs[0])
        return ctx.target_z_next[0]

    # ---- Eq. 9: curiosity in the TD target -----------------------------------------------------
    def intrinsic_reward(self, ctx: UpdateContext) -> torch.Tensor:
        if self.curiosity_query == "target":  # official code: g(f_k(o), h(a)) vs f_k(o')
            q = self.critic_target.encoder(ctx.obs[0])
        else:  # paper: the query q = f_q(o) the critic uses (its conv pass, shared)
            q = self.critic.encoder.head(ctx.obs_conv.detach())
        error = fdm_prediction_error(self.dynamics(q, ctx.batch.action), ctx.target_z_next[0], self.curiosity_error)
        self.max_error = torch.maximum(self.max_error, error.max())
        self.max_extrinsic = torch.maximum(self.max_extrinsic, ctx.batch.reward.max())
        r_i = curiosity_reward(error, self.max_error, self.max_extrinsic, ctx.env_step,
                               self.intrinsic_weight, self.intrinsic_decay)
        ctx.metrics.update(fdm_error=error.mean(), intrinsic_reward=r_i.mean())
        return r_i

    def td_reward(self, ctx: UpdateContext) -> torch.Tensor:
        if not self.curiosity:
            return ctx.batch.reward
        return ctx.batch.reward + self.intrinsic_reward(ctx)

    # ---- Eq. 6: the contrastive forward-dynamics loss ------------------------------------------
    def auxiliary_loss(self, ctx: UpdateContext, conv: torch.Tensor) -> torch.Tensor:
        q = self.critic.encoder.head(conv)  # query feature of obs, with grad into the encoder
        if self.fdm:
            loss = info_nce(self.dynamics(q, ctx.batch.action), self.next_keys(ctx), self.W)
        else:  # ablation "no FDM": contrast q with the key of the same observation (CURL-like)
            loss = info_nce(q, self._positive_keys(ctx), self.W)
        if self.fdm and self.curl_weight > 0:  # official code: 0.8 FDM-InfoNCE + 0.2 CURL-InfoNCE
            curl = info_nce(q, self._positive_keys(ctx), self.W)
            ctx.metrics.update(fdm_infonce=loss.detach(), curl_infonce=curl.detach())
            loss = (1 - self.curl_weight) * loss + self.curl_weight * curl
        ctx.metrics["aux_loss"] = loss.detach()
        return loss

    def _positive_keys(self, ctx: UpdateContext) -> torch.Tensor:
        with torch.no_grad():
            return self.critic_target.encoder(ctx.extra["obs_pos"])

    # ---- diagnostics for one transition (Rerun viewer) -----------------------------------------
    @torch.no_grad()
    def transition_diagnostics(self, obs, action, next_obs, env_step: int) -> dict[str, float]:
        """FDM error, the intrinsic reward it implies now, and sim(q', k'+) for one transition
        (centre crops, no update of the running maxima). Agents with an FDM only (`has_fdm`)."""
        encoder = self.critic_target.encoder if self.curiosity_query == "target" else self.critic.encoder
        predicted = self.dynamics(encoder(self.one_obs(obs)), self.one_action(action))
        key = self.critic_target.encoder(self.one_obs(next_obs))
        error = fdm_prediction_error(predicted, key, self.curiosity_error)
        r_i = curiosity_reward(error, self.max_error, self.max_extrinsic, env_step, self.intrinsic_weight,
                               self.intrinsic_decay)
        sim = similarity_logits(predicted, key, self.W)
        return {"fdm_error": float(error), "intrinsic_reward": float(r_i), "positive_similarity": float(sim)}

    # ---- checkpoints ---------------------------------------------------------------------------
    @property
    def has_fdm(self) -> bool:
        return self.dynamics is not None

    def modules(self):
        return {**super().modules(), **({"dynamics": self.dynamics} if self.has_fdm else {})}

    def extra_state(self) -> dict:
        return {"W": None if self.W is None else self.W.detach().clone(),
                "max_error": self.max_error.clone(), "max_extrinsic": self.max_extrinsic.clone()}

    def load_extra_state(self, state: dict) -> None:
        with torch.no_grad():
            if self.W is not None:
                self.W.copy_(state["W"])
        self.max_error = state["max_error"].to(self.device)
        self.max_extrinsic = state["max_extrinsic"].to(self.device)

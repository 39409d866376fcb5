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
`ccfdm` follows the paper, `ccfdm_code` the official code (thanhkaist/CCFDM1). Each order of `update_schedule`
is one update function, top to bottom, its lines commented with Algorithm 1's (or the official code's):
`update_algorithm_1`, `update_official_code`, `update_merged`, chosen once at construction.

The no-FDM ablation (`fdm=false`) has no h and g at all, hence no prediction error and no curiosity (the
config refuses curiosity without an FDM): what is left is CURL's contrast of q with the key of o itself,
with the preset's other settings (docs/presets.md "The no-FDM ablation"). The settings only the FDM reads
(`FDM_SETTINGS`) are then left out of its config, so its recorded config.yaml holds none that has no effect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from ccfdm.harness.agent_schema import RepresentationConfig, at_least, one_of, within
from ccfdm.harness.losses import info_nce, similarity_logits
from ccfdm.harness.nets import mlp, weight_init
from ccfdm.harness.replay import Batch
from ccfdm.harness.representation import RepresentationAgent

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
class CCFDMConfig(RepresentationConfig):
    """CCFDM's settings on top of the SAC core's (values and sources: ccfdm/config/agent/ccfdm.yaml)."""

    similarity: str = one_of(*SIMILARITIES)
    fdm: bool = field()
    curiosity: bool = field()
    # FDM_SETTINGS: None (left out) without the FDM
    intrinsic_weight: float | None = at_least(0, optional=True)  # C
    intrinsic_decay: float | None = at_least(0, optional=True)  # gamma, per env step
    curiosity_error: str | None = one_of(*CURIOSITY_ERRORS, optional=True)
    curiosity_query: str | None = one_of("online", "target", optional=True)
    curl_weight: float | None = within(0, 1, low_open=False, optional=True)
    fdm_hidden_dim: int | None = at_least(1, optional=True)
    fdm_hidden_layers: int | None = at_least(1, optional=True)
    fdm_init: str | None = one_of(*FDM_INITS, optional=True)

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


class EncodedBatch(NamedTuple):
    """What Algorithm 1's lines 3-6 leave for the steps of an update: the batch, the views of o and o' (and CURL's
    positive crop of o), the conv of o, the keys f_k(o'), the TD target's reward, the metrics so far."""

    batch: Batch
    obs: list[torch.Tensor]
    next_obs: list[torch.Tensor]
    obs_pos: torch.Tensor | None
    conv: list[torch.Tensor]
    key_next: list[torch.Tensor]
    reward: torch.Tensor
    metrics: dict[str, torch.Tensor]


class CCFDMAgent(RepresentationAgent):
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
        self._update_in_order = {"aux_first": self.update_algorithm_1, "code": self.update_official_code,
                                 "merged": self.update_merged}[c.update_schedule]

    # ---- the update: one function per order, chosen at construction -----------------------------
    def update(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        """One CCFDM update in the order of the preset's `update_schedule` (docs/presets.md "The update schedule"),
        chosen once at construction: `update_algorithm_1` (aux_first, `ccfdm`), `update_official_code` (code,
        `ccfdm_code`), `update_merged` (merged, an ablation)."""
        return self._update_in_order(replay, env_step)

    def update_algorithm_1(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        """Algorithm 1, lines 3-11: r_i and the contrastive step from the features before any step, then the RL step
        at the new weights."""
        s = self._sample_and_encode(replay, env_step)  # lines 3-6
        metrics, conv = s.metrics, s.conv
        if self._due(self.aux_update_every):  # line 7: f_q, h and g (and W) by the contrastive loss (Eq. 6)
            aux_loss, aux_metrics = self.contrastive_loss(conv[0], s.batch.action, s.key_next[0], s.obs_pos)
            metrics.update(aux_metrics)
            self._step(aux_loss, self.aux_opts)
            conv = [self.critic.encoder.trunk(o) for o in s.obs]  # f_q moved: the critic reads a new pass
        # line 8: f_q and the critic by SAC with the intrinsic reward (the actor and temperature with it)
        target_q = self.td_target_mean(s.reward, s.batch.discount, s.next_obs, s.key_next)
        metrics.update(self.update_critic(conv, s.batch.action, target_q))
        if self._due(self.actor_update_every):
            metrics.update(self.update_actor_and_alpha(self.conv_pass(s.obs[0], grad=False)))
        if self._due(self.target_update_every):  # lines 9-11: the momentum (key) encoder
            self.update_target()
        metrics["batch_reward"] = s.batch.reward.mean()
        return metrics

    def update_official_code(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        """The official code's order (`CurlSacAgentE2E_RI.update`, ccfdm/reference_update.py): r_i, critic, actor
        and temperature, target EMA, contrastive step."""
        s = self._sample_and_encode(replay, env_step)  # sample_cpc, conpute_intrinsic_reward
        metrics = s.metrics
        aux_due, actor_due = self._due(self.aux_update_every), self._due(self.actor_update_every)
        target_due = self._due(self.target_update_every)
        # update_critic with the intrinsic reward
        target_q = self.td_target_mean(s.reward, s.batch.discount, s.next_obs, s.key_next)
        metrics.update(self.update_critic(s.conv, s.batch.action, target_q))
        # one conv pass of o at the critic's new weights: the actor's input (detached), the query (with grad)
        if actor_due or aux_due:
            conv_after = self.conv_pass(s.obs[0], grad=aux_due)
        if actor_due:  # update_actor_and_alpha
            metrics.update(self.update_actor_and_alpha(conv_after))
        if target_due:  # soft_update_params of the Q heads and the encoder (= the key encoder)
            self.update_target()
        if aux_due:  # update_cpc_v1, its keys k' = f_k(o') anew where the EMA step has moved f_k
            key = s.key_next[0]
            if target_due and self.fdm:
                with torch.no_grad():
                    key = self.critic_target.encoder(s.next_obs[0])
            aux_loss, aux_metrics = self.contrastive_loss(conv_after, s.batch.action, key, s.obs_pos)
            metrics.update(aux_metrics)
            self._step(aux_loss, self.aux_opts)
        metrics["batch_reward"] = s.batch.reward.mean()
        return metrics

    def update_merged(self, replay, env_step: int) -> dict[str, torch.Tensor]:
        """Algorithm 1's lines 7 and 8 in one backward through the conv of line 5, the actor on it, detached (an
        ablation: one conv pass of o per update)."""
        s = self._sample_and_encode(replay, env_step)  # lines 3-6
        metrics = s.metrics
        aux_due = self._due(self.aux_update_every)
        if aux_due:
            aux_loss, aux_metrics = self.contrastive_loss(s.conv[0], s.batch.action, s.key_next[0], s.obs_pos)
            metrics.update(aux_metrics)
        target_q = self.td_target_mean(s.reward, s.batch.discount, s.next_obs, s.key_next)
        critic_loss, critic_metrics = self.critic_loss(s.conv, s.batch.action, target_q)
        metrics.update(critic_metrics)
        if aux_due:
            self._step(critic_loss + aux_loss, [self.critic_opt, *self.aux_opts])
        else:
            self._step(critic_loss, [self.critic_opt])
        if self._due(self.actor_update_every):
            metrics.update(self.update_actor_and_alpha(s.conv[0]))
        if self._due(self.target_update_every):  # lines 9-11
            self.update_target()
        metrics["batch_reward"] = s.batch.reward.mean()
        return metrics

    def _sample_and_encode(self, replay, env_step: int) -> EncodedBatch:
        """Algorithm 1, lines 3-6, shared by every order: the batch, its views, the conv of o, the keys of o' and
        the TD target's reward with r_i (Eq. 9) from the features before any step."""
        self.num_updates += 1
        batch = replay.sample(self.batch_size, self.device)  # line 3: sample B from D
        # line 4: augment B (one view of o and of o': DrQ's M and K are 1 in every preset); CURL's positive, an
        # independent crop of o, where a CURL InfoNCE term is
        obs = [self.augment(batch.obs) for _ in range(self.num_q_augs)]
        next_obs = [self.augment(batch.next_obs) for _ in range(self.num_target_augs)]
        obs_pos = self.augment(batch.obs) if self.contrasts_positive else None
        metrics = {}
        # line 5: q = f_q(o) from the conv of o (the critic's input too) and k' = f_k(o') (the TD target's too)
        conv = [self.critic.encoder.trunk(o) for o in obs]
        with torch.no_grad():
            key_next = [self.critic_target.encoder(o) for o in next_obs]
            # line 6: the intrinsic reward r_i (Eq. 9), from the features before any step
            reward = batch.reward
            if self.curiosity:
                r_i, error = self.intrinsic_reward(conv[0], obs[0], batch.action, key_next[0], batch.reward,
                                                   env_step)
                metrics.update(fdm_error=error.mean(), intrinsic_reward=r_i.mean())
                reward = batch.reward + r_i
        return EncodedBatch(batch, obs, next_obs, obs_pos, conv, key_next, reward, metrics)

    @property
    def contrasts_positive(self) -> bool:
        """Whether the contrastive loss has a CURL term (no FDM, or `curl_weight` > 0), hence a positive crop."""
        return not self.fdm or self.curl_weight > 0

    # ---- Eq. 9: curiosity in the TD target -----------------------------------------------------
    def intrinsic_reward(self, conv, obs, action, key_next, extrinsic, env_step: int):
        """Eq. 9's r_i and the FDM error it scales, ||g(q, h(a)) - k'||, per sample; raises the running maxima.
        q is f_q(o) from the critic's `conv` of obs (the paper's Fig. 2), or f_k(obs) (`curiosity_query: target`,
        the official code); k' = f_k(o') is `key_next`."""
        if self.curiosity_query == "target":  # official code: g(f_k(o), h(a)) vs f_k(o')
            q = self.critic_target.encoder(obs)
        else:  # paper: the query q = f_q(o) the critic uses (its conv pass, shared)
            q = self.critic.encoder.head(conv.detach())
        error = fdm_prediction_error(self.dynamics(q, action), key_next, self.curiosity_error)
        self.max_error = torch.maximum(self.max_error, error.max())
        self.max_extrinsic = torch.maximum(self.max_extrinsic, extrinsic.max())
        r_i = curiosity_reward(error, self.max_error, self.max_extrinsic, env_step,
                               self.intrinsic_weight, self.intrinsic_decay)
        return r_i, error

    # ---- Eq. 6: the contrastive forward-dynamics loss ------------------------------------------
    def contrastive_loss(self, conv, action, key_next, obs_pos) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Eq. 6: InfoNCE of q' = g(q, h(a)) against the keys k' = f_k(o') of the batch (`key_next`), q = f_q(o)
        from `conv` with grad into the encoder; `curl_weight` mixes in CURL's InfoNCE of q against f_k(o_pos)
        (the official code: 0.8 / 0.2). Without an FDM: CURL's InfoNCE alone. With its metrics."""
        q = self.critic.encoder.head(conv)  # query feature of obs, with grad into the encoder
        metrics = {}
        if self.fdm:
            loss = info_nce(self.dynamics(q, action), key_next, self.W)
        else:  # ablation "no FDM": contrast q with the key of the same observation (CURL-like)
            loss = info_nce(q, self.positive_keys(obs_pos), self.W)
        if self.fdm and self.curl_weight > 0:  # official code: 0.8 FDM-InfoNCE + 0.2 CURL-InfoNCE
            curl = info_nce(q, self.positive_keys(obs_pos), self.W)
            metrics.update(fdm_infonce=loss.detach(), curl_infonce=curl.detach())
            loss = (1 - self.curl_weight) * loss + self.curl_weight * curl
        metrics["aux_loss"] = loss.detach()
        return loss, metrics

    def positive_keys(self, obs_pos: torch.Tensor) -> torch.Tensor:
        """k+ = f_k(o_pos), the key encoder on CURL's positive crop."""
        with torch.no_grad():
            return self.critic_target.encoder(obs_pos)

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

"""The CURL / RAD / CCFDM networks (SAC-AE lineage), see docs/protocol.md.

- ConvTrunk: obs/255 -> conv3x3(32, stride 2) -> 3 x conv3x3(32, stride 1), ReLU after each
  (84 -> 41 -> 39 -> 37 -> 35; 39,200 features). Shared by critic and actor (tied weights).
  Delta-orthogonal conv init (CURL / SAC-AE code) or full orthogonal init (DrQ code).
- Head: Linear -> 50 -> LayerNorm (no tanh; DrQ and SAC-AE add tanh). The critic's head is part
  of the encoder the critic loss trains; the actor has its own head over the same conv output.
- Actor: MLP 50 -> 1024 -> 1024 -> 2|A|, tanh-squashed Gaussian, log_std in [-10, 2] by tanh
  rescaling. Critic: two Q MLPs on concat(feature, action), 1024 x 2 hidden.
For state observations (SAC-state) the trunk and heads are identities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

CONV_INITS = ("delta_orthogonal", "orthogonal")


def weight_init(m: nn.Module, conv_init: str = "delta_orthogonal") -> None:
    """Orthogonal Linear init with zero bias; conv init:

    - `delta_orthogonal` (Xiao et al. 2018): zero kernels but an orthogonal centre tap (CURL / SAC-AE code);
    - `orthogonal`: orthogonal init of the whole 4-D kernel viewed as [out, in*k*k] (DrQ code).
    Both with the ReLU gain and zero bias."""
    if isinstance(m, nn.Linear):
        nn.init.orthogonal_(m.weight.data)
        m.bias.data.fill_(0.0)
    elif isinstance(m, nn.Conv2d):
        m.bias.data.fill_(0.0)
        gain = nn.init.calculate_gain("relu")
        if conv_init == "orthogonal":
            nn.init.orthogonal_(m.weight.data, gain)
            return
        m.weight.data.fill_(0.0)
        mid = m.weight.size(2) // 2
        nn.init.orthogonal_(m.weight.data[:, :, mid, mid], gain)


@dataclass(frozen=True)
class ConvCompute:
    """How the conv trunk runs its passes; the math is the same but for summation order (and bf16).

    chunk: samples per conv pass (0: the whole batch). Cache-sized chunks keep the activations of one
      pass in cache on a CPU, where one batch-512 pass is slower than four of 128.
    channels_last: NHWC activations and kernels, the layout oneDNN / cuDNN convolve fastest in.
    autocast: None, or "bf16" (lower precision: a different experiment, recorded with the run)."""

    chunk: int = 0
    channels_last: bool = False
    autocast: str | None = None


class JoinMaps(torch.autograd.Function):
    """The chunks' [n, C, H, W] feature maps (any memory format) as one float32 [B, C*H*W] tensor in NCHW order.
    Forward: one copy per chunk straight into its rows (a flatten, then a cat, would copy twice); backward: each
    chunk gets a view of its rows of the gradient (copying into slices of one tensor instead would make autograd
    clone the whole gradient). Only copies: the numbers are those of torch.cat([m.float().flatten(1), ...])."""

    @staticmethod
    def forward(ctx, *maps: torch.Tensor) -> torch.Tensor:
        ctx.shapes, ctx.dtypes = [m.shape for m in maps], [m.dtype for m in maps]
        out = torch.empty(sum(m.shape[0] for m in maps), maps[0][0].numel(), device=maps[0].device)
        start = 0
        for m in maps:
            out[start:start + len(m)].view(m.shape).copy_(m)
            start += len(m)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        rows = grad.split([shape[0] for shape in ctx.shapes])
        return tuple(g.reshape(shape).to(dtype) for g, shape, dtype in zip(rows, ctx.shapes, ctx.dtypes))


class ConvTrunk(nn.Module):
    def __init__(self, obs_shape: tuple[int, ...], num_filters: int = 32, num_layers: int = 4, centred: bool = False):
        super().__init__()
        self.centred = centred  # obs / 255 - 0.5 (DrQ-v2's Encoder) instead of obs / 255
        # In-place ReLUs: a conv's backward reads its input and weights, never its output, so the ReLU may
        # overwrite it (the same numbers, one activation buffer fewer per layer).
        layers = [nn.Conv2d(obs_shape[0], num_filters, 3, stride=2), nn.ReLU(inplace=True)]
        for _ in range(num_layers - 1):
            layers += [nn.Conv2d(num_filters, num_filters, 3, stride=1), nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers)
        self.in_shape = tuple(obs_shape)
        self.compute = ConvCompute()
        with torch.no_grad():
            self.out_dim = int(self.convs(torch.zeros(1, *obs_shape)).numel())

    def set_compute(self, compute: ConvCompute) -> None:
        """Choose chunking, memory format and precision (before the optimizers take their first step)."""
        self.compute = compute
        self.convs.to(memory_format=self._memory_format)

    @property
    def _memory_format(self) -> torch.memory_format:
        return torch.channels_last if self.compute.channels_last else torch.contiguous_format

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """[B, C, H, W] frames (uint8, 0-255) -> [B, out_dim] features, in NCHW order whatever the compute."""
        chunk = self.compute.chunk
        if not chunk or obs.shape[0] <= chunk:
            return self._convolve(obs).float().flatten(1)
        return JoinMaps.apply(*[self._convolve(part) for part in obs.split(chunk)])

    def scaled(self, obs: torch.Tensor) -> torch.Tensor:
        """obs / 255 as float32 in the trunk's memory format: one copy, then an in-place division (the same
        numbers as obs.float() / 255)."""
        x = torch.empty(obs.shape, dtype=torch.float32, device=obs.device, memory_format=self._memory_format)
        x.copy_(obs).div_(255.0)
        return x.sub_(0.5) if self.centred else x

    def _convolve(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.scaled(obs)
        if self.compute.autocast == "bf16":
            with torch.autocast(device_type=x.device.type, dtype=torch.bfloat16):
                return self.convs(x)
        return self.convs(x)


class Head(nn.Module):
    """Linear -> LayerNorm (-> tanh for DrQ/SAC-AE)."""

    def __init__(self, in_dim: int, feature_dim: int, tanh: bool = False):
        super().__init__()
        self.linear = nn.Linear(in_dim, feature_dim)
        self.norm = nn.LayerNorm(feature_dim)
        self.tanh = tanh
        self.out_dim = feature_dim

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        z = self.norm(self.linear(h))
        return torch.tanh(z) if self.tanh else z


class Identity(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.out_dim = dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.float()


class Encoder(nn.Module):
    """Trunk then head: the critic's encoder, which the critic (and auxiliary) losses train."""

    def __init__(self, trunk: nn.Module, head: nn.Module):
        super().__init__()
        self.trunk, self.head = trunk, head
        self.out_dim = head.out_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(obs))


def mlp(in_dim: int, hidden_dim: int, out_dim: int, depth: int = 2) -> nn.Sequential:
    layers, d = [], in_dim
    for _ in range(depth):
        layers += [nn.Linear(d, hidden_dim), nn.ReLU()]
        d = hidden_dim
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def make_encoder(obs_type: str, obs_shape, feature_dim: int, tanh: bool) -> Encoder:
    if obs_type == "pixels":
        trunk = ConvTrunk(obs_shape)
        return Encoder(trunk, Head(trunk.out_dim, feature_dim, tanh))
    dim = int(obs_shape[0])
    return Encoder(Identity(dim), Identity(dim))


class QFunction(nn.Module):
    def __init__(self, feature_dim: int, action_dim: int, hidden_dim: int):
        super().__init__()
        self.net = mlp(feature_dim + action_dim, hidden_dim, 1)

    def forward(self, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([z, action], dim=-1))


class Critic(nn.Module):
    """Encoder + twin Q heads (clipped double Q)."""

    def __init__(self, encoder: Encoder, action_dim: int, hidden_dim: int):
        super().__init__()
        self.encoder = encoder
        self.Q1 = QFunction(encoder.out_dim, action_dim, hidden_dim)
        self.Q2 = QFunction(encoder.out_dim, action_dim, hidden_dim)

    def q_from_conv(self, conv: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.encoder.head(conv)
        return self.Q1(z, action), self.Q2(z, action)

    def forward(self, obs, action):
        return self.q_from_conv(self.encoder.trunk(obs), action)


TANH_LOG_DETS = ("epsilon", "exact")


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """Entropy of the pre-tanh diagonal Gaussian, per sample: 0.5 |A| (1 + log 2 pi) + sum_i log sigma_i (what
    train.csv's `entropy` and the viewer's policy/entropy show; the tanh squashing is not counted)."""
    return 0.5 * log_std.shape[-1] * (1.0 + math.log(2 * math.pi)) + log_std.sum(dim=-1)


def squashed_gaussian_log_prob(noise: torch.Tensor, log_std: torch.Tensor, u: torch.Tensor, pi: torch.Tensor,
                               tanh_log_det: str = "epsilon") -> torch.Tensor:
    """log pi(a|s) of a = pi = tanh(u), u = mu + std * noise: the Gaussian log-density minus
    sum log(1 - tanh(u)^2), the tanh change of variables (SAC, Haarnoja et al. 2018, App. C).

    `epsilon`: log(relu(1 - a^2) + 1e-6), as the CURL / SAC-AE / CCFDM code;
    `exact`: 2 (log 2 - u - softplus(-2u)), the same term without the epsilon (DrQ's TanhTransform)."""
    gaussian = (-0.5 * noise.pow(2) - log_std).sum(-1, keepdim=True) - 0.5 * math.log(2 * math.pi) * noise.size(-1)
    if tanh_log_det == "exact":
        log_det = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
    else:
        log_det = torch.log(torch.relu(1 - pi.pow(2)) + 1e-6)
    return gaussian - log_det.sum(-1, keepdim=True)


class Actor(nn.Module):
    """Own head over the (detached) conv features, then a tanh-Gaussian policy MLP."""

    def __init__(self, head: nn.Module, action_dim: int, hidden_dim: int, log_std_min: float, log_std_max: float,
                 tanh_log_det: str = "epsilon"):
        super().__init__()
        self.head = head
        self.policy = mlp(head.out_dim, hidden_dim, 2 * action_dim)
        self.log_std_min, self.log_std_max = log_std_min, log_std_max
        self.tanh_log_det = tanh_log_det

    def forward(self, conv: torch.Tensor, sample: bool = True):
        """Returns (mean action, sampled action, log_pi, log_std); conv must already be detached."""
        mu, log_std = self.policy(self.head(conv)).chunk(2, dim=-1)
        log_std = torch.tanh(log_std)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (log_std + 1)
        if not sample:
            return torch.tanh(mu), None, None, log_std
        noise = torch.randn_like(mu)
        u = mu + noise * log_std.exp()
        pi = torch.tanh(u)
        return torch.tanh(mu), pi, squashed_gaussian_log_prob(noise, log_std, u, pi, self.tanh_log_det), log_std


@torch.no_grad()
def soft_update(net: nn.Module, target: nn.Module, tau: float) -> None:
    """theta_target <- tau * theta + (1 - tau) * theta_target (Polyak / EMA)."""
    params = list(net.parameters())
    if params:  # the identity encoder of state agents has none
        torch._foreach_lerp_(list(target.parameters()), params, tau)

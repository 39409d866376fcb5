"""Network initialisation, the tanh-Gaussian log-probability, and the conv trunk's compute modes."""

import copy
import math

import pytest
import torch
from torch.distributions import Normal
from torch.distributions.transforms import TanhTransform

from ccfdm.harness.nets import ConvCompute, ConvTrunk, JoinMaps, squashed_gaussian_log_prob, weight_init

GAIN = math.sqrt(2.0)  # calculate_gain("relu")


def conv_layers(trunk):
    return [m for m in trunk.convs if isinstance(m, torch.nn.Conv2d)]


def test_delta_orthogonal_init_has_only_an_orthogonal_centre_tap():
    torch.manual_seed(0)
    trunk = ConvTrunk((9, 84, 84))
    trunk.apply(weight_init)
    for conv in conv_layers(trunk):
        w = conv.weight.detach()
        off_centre = w.clone()
        off_centre[:, :, 1, 1] = 0
        assert torch.count_nonzero(off_centre) == 0
        centre = w[:, :, 1, 1]  # [out, in]
        gram = centre @ centre.T if centre.shape[0] <= centre.shape[1] else centre.T @ centre
        assert torch.allclose(gram, GAIN**2 * torch.eye(gram.shape[0]), atol=1e-4)
        assert torch.count_nonzero(conv.bias) == 0


def test_orthogonal_init_spans_the_whole_kernel():
    """DrQ's utils.weight_init: orthogonal_ over the 4-D weight viewed as [out, in * 3 * 3], ReLU gain."""
    torch.manual_seed(0)
    trunk = ConvTrunk((9, 84, 84))
    trunk.apply(lambda m: weight_init(m, "orthogonal"))
    for conv in conv_layers(trunk):
        w = conv.weight.detach().flatten(1)  # [32, in*9]: more columns than rows, so orthonormal rows
        assert torch.allclose(w @ w.T, GAIN**2 * torch.eye(w.shape[0]), atol=1e-4)
        off_centre = conv.weight.detach().clone()
        off_centre[:, :, 1, 1] = 0
        assert torch.count_nonzero(off_centre) > 0.9 * off_centre.numel() * 8 / 9
        assert torch.count_nonzero(conv.bias) == 0


def test_drq_uses_the_orthogonal_conv_init_and_the_exact_log_det():
    from ccfdm.harness.hydra_config import compose
    from ccfdm.harness.validation import instantiate_agent

    cfg = compose(["agent=drq", "agent.hidden_dim=32"])
    torch.manual_seed(0)
    agent = instantiate_agent(cfg, (9, 84, 84), (1,), "cpu")
    w = conv_layers(agent.critic.encoder.trunk)[1].weight.detach()
    assert torch.count_nonzero(w[:, :, 0, 0]) > 0, "not delta-orthogonal"
    assert agent.actor.tanh_log_det == "exact"
    assert compose(["agent=curl"]).agent.tanh_log_det == "epsilon"
    assert compose(["agent=curl"]).agent.conv_init == "delta_orthogonal"


def test_exact_tanh_log_det_equals_torch_distributions_and_epsilon_differs_near_saturation():
    torch.manual_seed(0)
    mu, log_std = torch.randn(4096, 6) * 2, torch.rand(4096, 6) * 3 - 2
    noise = torch.randn_like(mu)
    u = mu + noise * log_std.exp()
    pi = torch.tanh(u)
    exact = squashed_gaussian_log_prob(noise, log_std, u, pi, "exact")
    # DrQ's SquashedNormal: Normal(mu, std) through TanhTransform, log_prob of u's image
    gaussian = Normal(mu, log_std.exp()).log_prob(u).sum(-1, keepdim=True)
    tanh_log_det = TanhTransform().log_abs_det_jacobian(u, pi).sum(-1, keepdim=True)
    assert torch.allclose(exact, gaussian - tanh_log_det, atol=1e-4)
    eps = squashed_gaussian_log_prob(noise, log_std, u, pi, "epsilon")
    small = torch.abs(u).max(-1).values < 1
    assert torch.allclose(eps[small], exact[small], atol=1e-4), "the two agree away from saturation"
    assert (exact - eps).abs().max() > 1.0, "the epsilon caps log(1 - a^2) at log(1e-6) once |u| is large"


def trunk_grads(trunk, x, compute):
    net = copy.deepcopy(trunk)
    net.set_compute(compute)
    out = net(x)
    (out * torch.linspace(-1, 1, out.shape[1])).sum().backward()
    return out.detach(), [p.grad.detach().contiguous() for p in net.parameters()]


@pytest.mark.parametrize("compute", [ConvCompute(chunk=16), ConvCompute(channels_last=True),
                                     ConvCompute(chunk=24, channels_last=True)])
def test_chunked_and_channels_last_passes_equal_the_plain_pass(compute):
    torch.manual_seed(0)
    trunk = ConvTrunk((9, 64, 64))
    trunk.apply(weight_init)
    x = torch.randint(0, 256, (64, 9, 64, 64), dtype=torch.uint8)
    out, grads = trunk_grads(trunk, x, ConvCompute())
    out2, grads2 = trunk_grads(trunk, x, compute)
    assert out2.is_contiguous() and out2.shape == out.shape
    assert torch.allclose(out, out2, atol=1e-5)
    for g, g2 in zip(grads, grads2):
        assert torch.allclose(g, g2, atol=1e-4 * g.abs().max().item())


def straightforward_pass(trunk, obs, compute):
    """The trunk written plainly: obs.float() / 255, the layout asked for, ReLUs out of place, each chunk flattened,
    then joined by torch.cat."""
    net = copy.deepcopy(trunk)
    net.set_compute(compute)
    layers = [torch.nn.ReLU() if isinstance(m, torch.nn.ReLU) else m for m in net.convs]
    fmt = torch.channels_last if compute.channels_last else torch.contiguous_format

    def one(part):
        x = (part.float() / 255.0).contiguous(memory_format=fmt)
        for layer in layers:
            x = layer(x)
        return x.flatten(1)

    out = torch.cat([one(part) for part in obs.split(compute.chunk)]) if compute.chunk else one(obs)
    (out * torch.linspace(-1, 1, out.shape[1])).sum().backward()
    return out.detach(), [p.grad.detach().contiguous() for p in net.parameters()]


@pytest.mark.parametrize("compute", [ConvCompute(), ConvCompute(chunk=16), ConvCompute(chunk=24, channels_last=True)])
def test_the_trunk_equals_its_straightforward_pass_exactly(compute):
    # In-place ReLUs, the one-copy scaling and the chunks joined by JoinMaps change no number.
    torch.manual_seed(0)
    trunk = ConvTrunk((9, 64, 64))
    trunk.apply(weight_init)
    x = torch.randint(0, 256, (64, 9, 64, 64), dtype=torch.uint8)
    out, grads = trunk_grads(trunk, x, compute)
    ref, ref_grads = straightforward_pass(trunk, x, compute)
    assert torch.equal(out, ref)
    assert all(torch.equal(g, r) for g, r in zip(grads, ref_grads))


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_join_maps_equals_cat_of_flattened_maps_forward_and_backward(dtype):
    torch.manual_seed(0)
    maps = [torch.randn(n, 4, 5, 5).to(dtype).contiguous(memory_format=torch.channels_last).requires_grad_()
            for n in (3, 3, 2)]
    weights = torch.randn(8, 100)
    joined = JoinMaps.apply(*maps)
    (joined * weights).sum().backward()
    grads = [m.grad for m in maps]
    for m in maps:
        m.grad = None
    reference = torch.cat([m.float().flatten(1) for m in maps])
    (reference * weights).sum().backward()
    assert joined.dtype == torch.float32 and joined.is_contiguous() and torch.equal(joined, reference)
    assert all(g.dtype == dtype and torch.equal(g, m.grad) for g, m in zip(grads, maps))


def test_bf16_autocast_changes_the_numbers_a_little():
    torch.manual_seed(0)
    trunk = ConvTrunk((9, 64, 64))
    trunk.apply(weight_init)
    x = torch.randint(0, 256, (8, 9, 64, 64), dtype=torch.uint8)
    out, _ = trunk_grads(trunk, x, ConvCompute())
    low, _ = trunk_grads(trunk, x, ConvCompute(autocast="bf16"))
    assert low.dtype == torch.float32
    rel = ((low - out).abs().max() / out.abs().max()).item()
    assert 0 < rel < 0.05

"""Measurements of the harness shared by the bench (`make bench`) and a GPU window's bench: an agent built as a run
builds it, its update timed and its conv passes counted and bounded, and render speed. Timing helpers only; the
reports are the tools'.
"""

from __future__ import annotations

import copy
import time
from dataclasses import asdict

import numpy as np
import torch

from ccfdm.harness import compute as compute_lib
from ccfdm.harness.envs import DMCEnv, configure_gl, gl_renderer_string
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.nets import ConvTrunk
from ccfdm.harness.replay import Batch, FixedBatchReplay
from ccfdm.harness.validation import instantiate_agent


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


class PassCounter:
    """Counts conv-trunk forwards and the backwards through them (one per graph that reaches it)."""

    def __init__(self, agent):
        self.forwards = self.backwards = 0
        self.handles = []
        for module in agent.conv_trunks():
            self.handles.append(module.register_forward_hook(self._hook))

    def _hook(self, module, inputs, output):
        self.forwards += 1
        if output.requires_grad:
            output.register_hook(self._backward)

    def _backward(self, grad):
        self.backwards += 1

    def close(self):
        for h in self.handles:
            h.remove()


def random_batch(b, obs_shape, action_dim, device):
    g = torch.Generator(device="cpu").manual_seed(0)
    obs = torch.randint(0, 256, (b, *obs_shape), dtype=torch.uint8, generator=g).to(device)
    nxt = torch.randint(0, 256, (b, *obs_shape), dtype=torch.uint8, generator=g).to(device)
    return Batch(obs, (torch.rand(b, action_dim, generator=g) * 2 - 1).to(device),
                 torch.rand(b, 1, generator=g).to(device), torch.ones(b, 1, device=device), nxt)


def make_agent(name, batch_size, device, action_dim=1, precision="fp32", plain=False, overrides=()):
    """An agent as a run would build it: its conv trunk on the compute `ccfdm.train` would choose
    (measured and cached per device), or on the plain one (whole batch, NCHW) if `plain`."""
    cfg = compose([f"agent={name}", "task=cartpole_swingup", f"agent.batch_size={batch_size}",
                   f"compute.precision={precision}", *overrides])
    a = cfg.agent
    obs_shape = (9, a.render_size, a.render_size)
    torch.manual_seed(0)
    agent = instantiate_agent(cfg, obs_shape, (action_dim,), device)
    if not plain:
        agent.set_conv_compute(compute_lib.resolve(cfg.compute, online_trunk(agent), batch_size, device)[0])
    return agent, obs_shape


def online_trunk(agent) -> ConvTrunk | None:
    """The conv trunk an agent's conv compute is chosen on (its first); None for state agents."""
    return next(iter(agent.conv_trunks()), None)


def time_updates(step, n, device) -> float:
    """Median seconds per call of `step` over n calls (after one warm-up call)."""
    step()
    times = []
    for _ in range(n):
        sync(device)
        t = time.perf_counter()
        step()
        sync(device)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def trunk_pass_seconds(trunk: ConvTrunk, batch_size: int, device, repeats: int = 3) -> tuple[float, float]:
    """Best seconds of one forward (with grad) and of one backward of a copy of `trunk` at this batch size, on the
    compute the trunk runs: the cost of one conv pass, from which an update's bound follows."""
    net = copy.deepcopy(trunk).to(device)
    x = torch.rand(batch_size, *trunk.in_shape, device=device) * 255
    fwd, bwd = [], []
    for _ in range(repeats + 1):  # the first of each is a warm-up
        sync(device)
        t = time.perf_counter()
        y = net(x)
        sync(device)
        fwd.append(time.perf_counter() - t)
        t = time.perf_counter()
        y.sum().backward()
        sync(device)
        bwd.append(time.perf_counter() - t)
        net.zero_grad(set_to_none=True)
    return min(fwd[1:]), min(bwd[1:])


def conv_bound(passes: tuple[float, float], pass_seconds: tuple[float, float]) -> float:
    """An update's time if it did nothing but its conv passes: forwards x one forward + backwards x one backward."""
    return passes[0] * pass_seconds[0] + passes[1] * pass_seconds[1]


def bench_agent(name, batch_size, device, n, precision="fp32"):
    agent, obs_shape = make_agent(name, batch_size, device, precision=precision)
    replay = FixedBatchReplay(random_batch(batch_size, obs_shape, 1, device))
    counter = PassCounter(agent)
    agent.update(replay, 0)
    agent.update(replay, 0)  # two updates: the actor / target / aux cadence is every 2nd
    passes = (counter.forwards / 2, counter.backwards / 2)
    counter.close()
    seconds = time_updates(lambda: agent.update(replay, 0), n, device)
    row = {"agent": name, "batch_size": batch_size, "precision": precision,
           "conv_compute": asdict(online_trunk(agent).compute) if agent.obs_type == "pixels" else None,
           "update_s": round(seconds, 4),
           "conv_forwards_per_update": passes[0], "conv_backwards_per_update": passes[1]}
    if agent.obs_type == "pixels":
        pass_seconds = trunk_pass_seconds(online_trunk(agent), batch_size, device)
        bound = conv_bound(passes, pass_seconds)
        row.update(trunk_forward_s=round(pass_seconds[0], 4), trunk_backward_s=round(pass_seconds[1], 4),
                   conv_bound_s=round(bound, 4), update_over_bound=round(seconds / bound, 2))
    return row


def bench_render(frames: int):
    configure_gl()
    out, frames_by_shadow = {}, {}
    for shadow in (None, 1024):
        env = DMCEnv("cartpole_swingup", action_repeat=8, seed=0, image_size=100, shadow_size=shadow)
        env.reset()
        frames_by_shadow[shadow] = env.render().astype(np.float64)  # same seed: same state
        t = time.perf_counter()
        for _ in range(frames):
            env.render()
        out[f"render_fps_shadow_{env.shadow_size}"] = round(frames / (time.perf_counter() - t), 1)
        out["gl_renderer"] = gl_renderer_string(env.physics)
    pixel_diff = np.abs(frames_by_shadow[None] - frames_by_shadow[1024]).mean()
    out["mean_abs_pixel_diff_shadow_1024_vs_model"] = round(float(pixel_diff), 4)
    return out

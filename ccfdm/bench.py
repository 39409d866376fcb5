"""`make bench`: speed and memory of the harness on the present device (a script, not a test).

Prints and writes `results/bench/bench-<device>-<time>.json` (with provenance) holding:
replay bytes per transition, render frames/s, the conv trunk's forward + backward rate against the
machine's fp32 matrix-product rate (plain, with the measured chunk / memory format, and in bf16),
each agent's update time at batch 128 and 512 (and the ratio) with its conv-encoder forward/backward passes
per update and its bound (those passes times the trunk's measured time per forward and per backward: an
update that did nothing else; `update_over_bound` says how far above it the update is), the optimised CCFDM
updates against the official-order reference update (same state and batch; the reference runs the plain
trunk, as the official code), and end-to-end env steps/s. Speeds are compared only as ratios measured in this
one run.

`--profile AGENT [--set agent.<field>=<value>]` lists where that update's time goes (torch.profiler's operators
by self CPU time). `--updates-only` times only the updates; `--malloc default` leaves glibc's malloc as it is (training
retains freed memory: `retain_freed_memory`), for an A/B of the two in alternating processes. Each file
records the minor page faults and CPU seconds (user, system) of its updates.
"""

from __future__ import annotations

import argparse
import copy
import json
import resource
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from ccfdm.harness import compute as compute_lib
from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.benchmark import EPISODE_ENV_STEPS, PAPER_ACTION_REPEAT
from ccfdm.harness.envs import configure_gl
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.loop import Trainer, run
from ccfdm.harness.measure import (
    FixedBatchReplay,
    PassCounter,
    bench_agent,
    bench_render,
    make_agent,
    random_batch,
    sync,
    time_updates,
)
from ccfdm.harness.nets import ConvCompute, ConvTrunk
from ccfdm.harness.provenance import now_iso
from ccfdm.harness.replay import FrameReplay
from ccfdm.harness.runtime import base_meta, resolve_device, retain_freed_memory
from ccfdm.reference_update import reference_update


def pixel_agents() -> list[str]:
    """The registry's agents that learn from pixels (what the update and encoder benches time)."""
    return [a for a in agent_names() if compose([f"agent={a}"]).agent.obs_type == "pixels"]


def trunk_flops(trunk: ConvTrunk) -> int:
    """FLOPs of one sample's forward + backward: per conv 2 x MACs forward, as many for the weight
    gradient, and as many for the input gradient except at the first layer (the input needs none)."""
    x, total = torch.zeros(1, *trunk.in_shape), 0
    for i, layer in enumerate(trunk.convs):
        y = layer(x)
        if isinstance(layer, torch.nn.Conv2d):
            macs = y.numel() * layer.in_channels * layer.kernel_size[0] * layer.kernel_size[1]
            total += 2 * macs * (2 if i == 0 else 3)
        x = y
    return total


def matmul_gflops(device, n=4096, repeats=3) -> float:
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    a @ b
    sync(device)
    t = time.perf_counter()
    for _ in range(repeats):
        a @ b
    sync(device)
    return 2 * n**3 * repeats / (time.perf_counter() - t) / 1e9


def bench_conv(batch_sizes, device) -> dict:
    """The trunk's forward + backward (9x84x84 input) per compute mode, as GFLOP/s and as a share of
    the fp32 matrix-product rate measured in the same run."""
    torch.manual_seed(0)
    trunk = ConvTrunk((9, 84, 84)).to(device)
    flops = trunk_flops(trunk)
    peak = matmul_gflops(device)
    out = {"matmul_fp32_gflops": round(peak, 1), "trunk_flops_per_sample_fwd_bwd": flops, "trunk": []}
    for b in batch_sizes:
        chosen, _ = compute_lib.resolve(compose([]).compute, trunk, b, device)
        modes = {"plain": ConvCompute(), "chosen": chosen,
                 "chosen_bf16": ConvCompute(chosen.chunk, chosen.channels_last, "bf16")}
        for label, mode in modes.items():
            s = compute_lib.time_trunk(trunk, mode, b, device, repeats=3)
            rate = flops * b / s / 1e9
            out["trunk"].append({"batch_size": b, "mode": label, **asdict(mode), "seconds": round(s, 4),
                                 "gflops": round(rate, 1), "share_of_matmul": round(rate / peak, 3)})
    return out


def profile_updates(name: str, batch_size: int, device, overrides=(), updates: int = 4) -> dict:
    """Where an agent's update spends its time: torch.profiler's operators over `updates` updates (after two warm-up
    updates), by self CPU time, with the conv passes counted and the median update timed on the same agent."""
    from torch.profiler import ProfilerActivity, profile

    agent, obs_shape = make_agent(name, batch_size, device, overrides=overrides)
    replay = FixedBatchReplay(random_batch(batch_size, obs_shape, 1, device))
    counter = PassCounter(agent)
    agent.update(replay, 0)
    agent.update(replay, 0)
    counter.close()
    seconds = time_updates(lambda: agent.update(replay, 0), 5, device)
    with profile(activities=[ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])) as p:
        for _ in range(updates):
            agent.update(replay, 0)
    ops = sorted(p.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in ops) or 1.0
    return {"agent": name, "overrides": list(overrides), "batch_size": batch_size, "update_s": round(seconds, 4),
            "conv_passes": [counter.forwards / 2, counter.backwards / 2], "updates_profiled": updates,
            "operators": [{"name": e.key, "calls": e.count, "self_cpu_s_per_update": round(e.self_cpu_time_total
                                                                                          / 1e6 / updates, 4),
                           "share": round(e.self_cpu_time_total / total, 3)} for e in ops[:15]]}


def bench_reference(batch_size, device, n):
    """ccfdm_code optimised vs the official-order reference, and the paper preset, same batch. The
    reference runs the plain trunk (whole batch, NCHW), as the official code does."""
    agent, obs_shape = make_agent("ccfdm_code", batch_size, device)
    replay = FixedBatchReplay(random_batch(batch_size, obs_shape, 1, device))
    reference = copy.deepcopy(agent)
    reference.set_conv_compute(ConvCompute())

    def ref_step():
        reference_update(reference, replay.batch, 0)

    counter = PassCounter(reference)
    ref_step()
    ref_step()
    ref_passes = (counter.forwards / 2, counter.backwards / 2)
    counter.close()
    # Interleave the timings so machine noise hits both alike.
    ref_t, opt_t = [], []
    paper, _ = make_agent("ccfdm", batch_size, device)
    paper_t = []
    for _ in range(n):
        ref_t.append(time_updates(ref_step, 1, device))
        opt_t.append(time_updates(lambda: agent.update(replay, 0), 1, device))
        paper_t.append(time_updates(lambda: paper.update(replay, 0), 1, device))
    ref_s, opt_s, paper_s = (float(np.median(t)) for t in (ref_t, opt_t, paper_t))
    return {
        "batch_size": batch_size, "reference_update_s": round(ref_s, 4),
        "reference_conv_forwards_per_update": ref_passes[0], "reference_conv_backwards_per_update": ref_passes[1],
        "ccfdm_code_update_s": round(opt_s, 4), "ccfdm_code_speedup": round(ref_s / opt_s, 3),
        "ccfdm_paper_update_s": round(paper_s, 4), "ccfdm_paper_speedup": round(ref_s / paper_s, 3),
    }


def bench_replay():
    replay = FrameReplay(10_000, (3, 100, 100), np.uint8, (6,), frame_stack=3)
    per_slot = replay.bytes_per_slot
    per_task = {task: round(per_slot * (1 + ar / EPISODE_ENV_STEPS), 1)  # + the episode-start frame's share
                for task, ar in PAPER_ACTION_REPEAT.items()}
    return {"replay_bytes_per_slot_9x100x100": round(per_slot, 1),
            "replay_bytes_per_transition_by_task": per_task,
            "curl_style_bytes_per_transition": 2 * 9 * 100 * 100,
            "replay_gb_at_100k": round(per_slot * 100_000 / 1e9, 2)}


def bench_end_to_end(agent: str, agent_steps: int, batch_size: int, device) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        warmup = 100
        cfg = compose([f"agent={agent}", "task=cartpole_swingup", f"env_steps={8 * agent_steps}",
                       f"agent.batch_size={batch_size}", f"train.warmup_agent_steps={warmup}",
                       f"train.eval_every_env_steps={8 * agent_steps}", "train.eval_episodes=1",
                       "train.eval_at_start=false", "train.progress=false", f"run_dir={tmp}/run",
                       f"train.log_every_updates={agent_steps}", "train.replay_capacity=5000",
                       f"device={device}"])
        t = time.perf_counter()
        run(cfg)
        total = time.perf_counter() - t
    return {"agent": agent, "batch_size": batch_size, "agent_steps": agent_steps, "warmup_agent_steps": warmup,
            "env_steps_per_s_incl_eval_and_setup": round(8 * agent_steps / total, 2)}


def bench_checkpoint(agent: str, task: str, env_steps: int, new_env_steps: int, batch_size: int, device) -> dict:
    """What a checkpoint of a real run costs at `env_steps`: its replay filled with real frames to that step
    (uniform random actions: an uncompressed chunk's size does not depend on what the frames show), the
    optimizers' moments present (a few updates). First the checkpoint that writes the whole replay (a run's
    first after a resume from nothing), then one after `new_env_steps` more: what a running run's wall-time
    checkpoint writes (latest.pt and a chunk of the new frames). Seconds and bytes of each, and the store's
    total."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = compose([f"agent={agent}", f"task={task}", f"env_steps={env_steps + new_env_steps}",
                       f"agent.batch_size={batch_size}", "train.progress=false", "train.tensorboard=false",
                       f"run_dir={tmp}/run", f"device={device}"])
        trainer = Trainer(cfg)
        env, replay, rng = trainer.env, trainer.replay, np.random.default_rng(0)

        def play(steps: int) -> None:
            done = trainer.env_step % EPISODE_ENV_STEPS == 0
            for _ in range(steps // cfg.action_repeat):
                if done:
                    env.reset()
                    replay.add_first(env.last_frame)
                action = rng.uniform(-1.0, 1.0, env.spec.action_shape).astype(np.float32)
                _, reward, done, discount = env.step(action)
                replay.add(action, reward, discount, env.last_frame)
                trainer.env_step += cfg.action_repeat

        t = time.perf_counter()
        play(env_steps)
        fill_s = time.perf_counter() - t
        for _ in range(4):  # every optimizer stepped at least once (actors update every 2nd call)
            trainer.agent.update(replay, trainer.env_step)
        trainer.t_start = time.time()
        record = trainer.record
        timed = []
        for steps in (0, new_env_steps):
            play(steps)
            t = time.perf_counter()
            trainer.checkpoint()
            timed.append(time.perf_counter() - t)
        chunks = sorted((record.replay_dir).glob("chunk_*.npz"))
        return {"agent": agent, "task": task, "batch_size": batch_size, "env_steps": env_steps,
                "new_env_steps": new_env_steps, "replay_slots": replay.total, "fill_s": round(fill_s, 1),
                "first_checkpoint_s": round(timed[0], 2), "checkpoint_s": round(timed[1], 2),
                "latest_pt_bytes": record.checkpoint_path.stat().st_size,
                "new_chunk_bytes": chunks[-1].stat().st_size,
                "store_bytes": sum(p.stat().st_size for p in record.checkpoint_dir.rglob("*") if p.is_file())}


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="auto")
    p.add_argument("--repeats", type=int, default=3, help="timed updates per measurement (median)")
    p.add_argument("--batch-sizes", default="128,512")
    p.add_argument("--agents", default=None, help="comma-separated (default: every pixel agent of the registry)")
    p.add_argument("--render-frames", type=int, default=60)
    p.add_argument("--bf16", default="ccfdm", help="agents whose update is also timed in bf16 ('' skips)")
    p.add_argument("--e2e-agent-steps", type=int, default=300, help="0 skips the end-to-end run")
    p.add_argument("--out", default="results/bench")
    p.add_argument("--updates-only", action="store_true",
                   help="time only the updates (no replay, render, conv, bf16, reference or end-to-end)")
    p.add_argument("--checkpoint-cost", default=None, metavar="AGENT:TASK",
                   help="only what a checkpoint of AGENT on TASK costs at --checkpoint-env-steps (seconds, bytes), "
                        "at the first batch size")
    p.add_argument("--checkpoint-env-steps", type=int, default=100000)
    p.add_argument("--checkpoint-new-env-steps", type=int, default=4000,
                   help="env steps between the two checkpoints timed (about 20 minutes of a reacher_easy run)")
    p.add_argument("--profile", default=None, metavar="AGENT",
                   help="only profile AGENT's update (torch.profiler, operators by self CPU time) at the first "
                        "batch size")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   help="agent override for --profile, e.g. agent.update_schedule=merged (repeatable)")
    p.add_argument("--malloc", choices=("retain", "default"), default="retain",
                   help="retain: glibc keeps freed memory, as training does; default: glibc as it is (for an A/B)")
    return p.parse_args(argv)


def profile_into(result: dict, agent: str, batch_size: int, device, overrides) -> None:
    """`--profile`: where the agent's update time goes, printed operator by operator."""
    result["profile"] = profile_updates(agent, batch_size, device, overrides)
    for op in result["profile"]["operators"]:
        print(op)
    print({k: v for k, v in result["profile"].items() if k != "operators"})


def bench_machine_into(result: dict, batch_sizes: list[int], device, render_frames: int) -> None:
    """What bounds every agent alike: replay bytes, render frames/s, the conv trunk against the matrix-product rate."""
    replay_facts = bench_replay()
    result.update(replay_facts)
    print(json.dumps(replay_facts, indent=1))
    result.update(bench_render(render_frames))
    print({k: v for k, v in result.items() if k.startswith("render") or k == "gl_renderer"})
    result["conv"] = bench_conv(batch_sizes, device)
    for row in result["conv"]["trunk"]:
        print(row, flush=True)
    print({"matmul_fp32_gflops": result["conv"]["matmul_fp32_gflops"]}, flush=True)


def bench_updates_into(result: dict, agents: list[str], batch_sizes: list[int], device, repeats: int,
                       retained: bool) -> None:
    """Each agent's update time at each batch size, the page faults and CPU seconds of those updates, and the
    update's growth from the smallest batch size to the largest."""
    result["updates"] = []
    usage_before = resource.getrusage(resource.RUSAGE_SELF)
    for b in batch_sizes:
        for name in agents:
            row = bench_agent(name, b, device, repeats)
            print(row, flush=True)
            result["updates"].append(row)
    usage = resource.getrusage(resource.RUSAGE_SELF)
    result["updates_usage"] = {"minor_page_faults": usage.ru_minflt - usage_before.ru_minflt,
                               "user_cpu_s": round(usage.ru_utime - usage_before.ru_utime, 2),
                               "system_cpu_s": round(usage.ru_stime - usage_before.ru_stime, 2)}
    print({"malloc_retains_freed": retained, **result["updates_usage"]})
    by = {(r["agent"], r["batch_size"]): r["update_s"] for r in result["updates"]}
    if len(batch_sizes) > 1:
        lo, hi = min(batch_sizes), max(batch_sizes)
        ratio_key = f"update_ratio_batch_{hi}_over_{lo}"
        result[ratio_key] = {name: round(by[(name, hi)] / by[(name, lo)], 2) for name in agents}
        print(result[ratio_key], flush=True)


def bench_beyond_updates_into(result: dict, args: argparse.Namespace, batch_sizes: list[int], device) -> None:
    """The bf16 updates, the optimised CCFDM update against the official-order reference, and end-to-end
    env steps/s."""
    if args.bf16:
        result["updates_bf16"] = [bench_agent(name, b, device, args.repeats, precision="bf16")
                                  for b in batch_sizes for name in args.bf16.split(",")]
        for row in result["updates_bf16"]:
            print(row, flush=True)
    result["reference"] = bench_reference(128, device, args.repeats)
    print(result["reference"], flush=True)
    if args.e2e_agent_steps:
        result["end_to_end"] = bench_end_to_end("sac_pixel", args.e2e_agent_steps, 128, str(device))
        print(result["end_to_end"])


def main(argv=None):
    args = parse_args(argv)
    configure_gl()
    device = resolve_device(args.device)
    torch.set_flush_denormal(True)  # as the training loop does
    retained = retain_freed_memory() if args.malloc == "retain" else False
    batch_sizes = [int(b) for b in args.batch_sizes.split(",")]
    result = {"started": now_iso(), **base_meta(device), "args": vars(args), "malloc_retains_freed": retained}
    if args.profile:
        profile_into(result, args.profile, batch_sizes[0], device, args.overrides)
        return write_result(result, args.out, device)
    if args.checkpoint_cost:
        agent, _, task = args.checkpoint_cost.partition(":")
        result["checkpoint"] = bench_checkpoint(agent, task, args.checkpoint_env_steps,
                                                args.checkpoint_new_env_steps, batch_sizes[0], device)
        print(result["checkpoint"])
        return write_result(result, args.out, device, kind="checkpoint")
    if not args.updates_only:
        bench_machine_into(result, batch_sizes, device, args.render_frames)
    agents = args.agents.split(",") if args.agents else pixel_agents()
    bench_updates_into(result, agents, batch_sizes, device, args.repeats, retained)
    if not args.updates_only:
        bench_beyond_updates_into(result, args, batch_sizes, device)
    return write_result(result, args.out, device)


def write_result(result: dict, out: str, device, kind: str = "bench") -> Path:
    result["finished"] = now_iso()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tag = "cuda" if device.type == "cuda" else "cpu"
    path = out / f"{kind}-{tag}-{time.strftime('%Y%m%d-%H%M%S')}.json"
    path.write_text(json.dumps(result, indent=2, default=str) + "\n")
    print(path)
    return path


if __name__ == "__main__":
    main()

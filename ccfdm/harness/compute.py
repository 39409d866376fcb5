"""How the conv trunk runs on the present device: chunk size and memory format, chosen by measurement.

The choice changes only the summation order of the convolutions (a test proves the parameters equal
within float noise), not the math; `compute.precision=bf16` does change it and is opt-in. The
measurement times the trunk's forward + backward at the run's batch size for every candidate and keeps
the plain pass unless another is clearly faster (`choose`); it is cached per device, library version and
shape under `cache_dir()`, so every run on one machine makes the same choice (runs starting together wait
for the first one's measurement), and a resumed run reuses the choice recorded in its meta.json.
"""

from __future__ import annotations

import copy
import fcntl
import json
import os
import platform
import time
from pathlib import Path

import torch

from ccfdm.harness.nets import ConvCompute, ConvTrunk
from ccfdm.harness.run_record import atomic_write

PRECISIONS = ("fp32", "bf16")
CHUNK_CANDIDATES = (256, 128, 64)  # samples per pass tried below the batch size (0 = the whole batch)
PLAIN = ConvCompute()  # the whole batch in one NCHW pass
CLEARLY_FASTER = 0.10  # the fraction of the plain pass's time another candidate must save to be chosen


def cache_dir() -> Path:
    """The suite's per-user cache: $CCFDM_CACHE, else $XDG_CACHE_HOME/ccfdm, else ~/.cache/ccfdm."""
    if os.environ.get("CCFDM_CACHE"):
        return Path(os.environ["CCFDM_CACHE"])
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ccfdm"


def device_key(device: torch.device) -> str:
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else _cpu_model()
    return f"{name} | torch {torch.__version__} | {torch.get_num_threads()} threads"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass

    return platform.processor() or platform.machine()


def time_trunk(trunk: ConvTrunk, compute: ConvCompute, batch_size: int, device: torch.device,
               repeats: int = 2) -> float:
    """Best seconds of one forward + backward of a copy of `trunk` under `compute` (no global RNG used)."""
    net = copy.deepcopy(trunk).to(device)
    net.set_compute(compute)
    g = torch.Generator(device="cpu").manual_seed(0)
    x = torch.randint(0, 256, (batch_size, *trunk.in_shape), dtype=torch.uint8, generator=g).to(device)

    def step():
        net.zero_grad(set_to_none=True)
        net(x).sum().backward()
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    step()  # warm-up: kernel selection, allocation
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        step()
        best = min(best, time.perf_counter() - t)
    return best


def candidates(batch_size: int) -> list[ConvCompute]:
    chunks = [0] + [c for c in CHUNK_CANDIDATES if c < batch_size]
    return [ConvCompute(chunk=c, channels_last=cl) for c in chunks for cl in (False, True)]


def cache_key(trunk: ConvTrunk, batch_size: int, device: torch.device) -> str:
    """What a measured choice holds for: the device (with library version and threads), input shape, batch."""
    return f"{device_key(device)} | in {list(trunk.in_shape)} | batch {batch_size}"


def measure(trunk: ConvTrunk, batch_size: int, device: torch.device) -> tuple[ConvCompute, dict[str, float]]:
    """The fastest candidate and every candidate's time (seconds, keyed 'chunk=<n> channels_last=<b>')."""
    times = {c: time_trunk(trunk, c, batch_size, device) for c in candidates(batch_size)}
    return choose(times), {f"chunk={c.chunk} channels_last={c.channels_last}": s for c, s in times.items()}


def choose(times: dict[ConvCompute, float]) -> ConvCompute:
    """The fastest candidate if it saves more than CLEARLY_FASTER of the plain pass's time, else the plain
    pass. Any other choice changes a run's numbers (the summation order), and inside that band the gain can
    be timing noise (the four candidates at batch 128 measured 0.419-0.463 s on the 2-core CPU machine, best
    of two each); a fixed default lets a rerun of a seed on a like machine repeat its numbers."""
    best = min(times, key=times.get)
    return best if times[best] < (1 - CLEARLY_FASTER) * times[PLAIN] else PLAIN


def resolve(setting, trunk, batch_size: int, device: torch.device,
            recorded: dict | None = None) -> tuple[ConvCompute, dict]:
    """The ConvCompute of a run from its `compute` config section.

    `recorded` (the choice in a resumed run's meta.json) wins over a new measurement, so a run keeps one
    summation order across its segments. Returns the choice and how it was made (for meta.json)."""
    precision = setting.precision
    bf16 = "bf16" if precision == "bf16" else None
    if not isinstance(trunk, ConvTrunk):  # state observations: no conv
        return ConvCompute(autocast=bf16), {"source": "no conv trunk"}
    if recorded is not None:
        return ConvCompute(chunk=recorded["chunk"], channels_last=recorded["channels_last"], autocast=bf16), \
            {"source": "recorded in meta.json at the run's start"}
    chunk, channels_last = setting.conv_chunk, setting.channels_last
    if chunk != "auto" and channels_last != "auto":
        return ConvCompute(chunk=int(chunk), channels_last=bool(channels_last), autocast=bf16), {"source": "config"}
    key = cache_key(trunk, batch_size, device)
    path = cache_dir() / "conv_compute.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    # Runs starting together on one machine measure once: the first measures while holding the lock, the
    # others wait and read its choice (measured under each other's load, they could choose differently).
    with open(path.with_name(path.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            cache = json.loads(path.read_text())
        except (OSError, ValueError):
            cache = {}
        if key not in cache:
            best, times = measure(trunk, batch_size, device)
            cache[key] = {"chunk": best.chunk, "channels_last": best.channels_last, "seconds": times}
            text = json.dumps(cache, indent=1, sort_keys=True) + "\n"
            atomic_write(path, lambda f: f.write(text.encode()), tmp_name=f"{path.name}.{os.getpid()}.tmp")
    entry = cache[key]
    chosen = ConvCompute(
        chunk=entry["chunk"] if chunk == "auto" else int(chunk),
        channels_last=entry["channels_last"] if channels_last == "auto" else bool(channels_last),
        autocast=bf16,
    )
    return chosen, {"source": f"measured ({path})", "key": key, "seconds": entry["seconds"]}


def check_threads(threads, field: str) -> None:
    """A thread count: auto or an integer >= 1 (ValueError naming `field`)."""
    if threads != "auto" and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise ValueError(f"{field}: must be auto or an integer >= 1, got {threads!r}")


def validate(setting) -> None:
    """Field checks of the `compute` config section (ValueError naming the field)."""
    chunk = setting.conv_chunk
    if chunk != "auto" and (isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 0):
        raise ValueError(f"compute.conv_chunk: must be auto or an integer >= 0 (0: the whole batch), got {chunk!r}")
    if setting.channels_last not in ("auto", True, False):
        raise ValueError(f"compute.channels_last: must be auto, true or false, got {setting.channels_last!r}")
    if setting.precision not in PRECISIONS:
        raise ValueError(f"compute.precision: {setting.precision!r} is not one of {', '.join(PRECISIONS)}")
    check_threads(setting.get("threads", "auto"), "compute.threads")
    for lever in LEVERS:
        if not isinstance(setting.get(lever, False), bool):
            raise ValueError(f"compute.{lever}: must be true or false, got {setting.get(lever)!r}")


def resolve_threads(setting, recorded: int | None) -> int:
    """The CPU threads of a run's torch ops: `compute.threads` (auto: torch's default, one per core) for a new
    run; a resumed run keeps the count recorded at its start, since the thread count changes how CPU kernels
    split their sums (the floating-point path). An explicit count that differs from the recorded one is refused."""
    threads = setting.get("threads", "auto")
    if recorded is not None:
        if threads != "auto" and int(threads) != int(recorded):
            raise ValueError(f"compute.threads: {threads} asked for, but the run in run_dir trained at {recorded} "
                             "threads, which a resume keeps (set auto or the recorded count)")
        return int(recorded)
    return torch.get_num_threads() if threads == "auto" else int(threads)


# ---- speed levers of a CUDA device ----------------------------------------------------------------
LEVERS = ("tf32", "compile")  # config keys under `compute`; channels_last is the conv choice above


def set_tf32(on: bool) -> None:
    """TF32 tensor-core math for matmuls and cuDNN convolutions (PyTorch's cuDNN default is on: set both).
    torch >= 2.9 has per-backend fp32_precision settings and warns on the old allow_tf32 flags."""
    if hasattr(torch.backends.cuda.matmul, "fp32_precision"):
        mode = "tf32" if on else "ieee"
        torch.backends.cuda.matmul.fp32_precision = mode
        torch.backends.cudnn.conv.fp32_precision = mode
    else:
        torch.backends.cuda.matmul.allow_tf32 = on
        torch.backends.cudnn.allow_tf32 = on


def compile_trunks(agent) -> int:
    """torch.compile every conv trunk of the agent in place (state_dict keys unchanged); returns how many."""
    trunks = agent.conv_trunks()
    for trunk in trunks:
        trunk.convs.compile()
    return len(trunks)


def apply_levers(setting, agent, device: torch.device) -> dict:
    """Switch on the levers the config asks for; returns what is on (meta.json's speed_levers).
    Both are CUDA levers: on a CPU they stay off whatever the config says."""
    cuda = device.type == "cuda"
    tf32 = bool(setting.get("tf32", False)) and cuda
    set_tf32(tf32)
    compiled = compile_trunks(agent) if cuda and setting.get("compile", False) else 0
    trunks = agent.conv_trunks()
    channels_last = bool(trunks[0].compute.channels_last) if trunks else False
    return {"tf32": tf32, "compile": compiled > 0, "channels_last": channels_last}

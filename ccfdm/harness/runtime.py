"""Runtime helpers of every tool: the device and its name, the global random generators (seeding, checkpointed
state), and the provenance of this process (code, library versions, device, host, command line)."""

from __future__ import annotations

import contextlib
import ctypes
import os
import platform
import random
import socket
import sys
from importlib.metadata import PackageNotFoundError, version

import numpy as np
import torch

from ccfdm.harness.provenance import git_state, portable_argv


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


# mallopt(3) parameters and the values set: the largest mmap threshold glibc accepts on 64-bit (HEAP_MAX_SIZE / 2),
# a trim threshold no run reaches, and a top pad that grows the heap in large steps.
MALLOPT_SETTINGS = {  # name: (its number in malloc.h, value)
    "M_MMAP_THRESHOLD": (-3, 32 << 20), "M_TRIM_THRESHOLD": (-1, 2**31 - 1), "M_TOP_PAD": (-2, 512 << 20)}


def retain_freed_memory() -> bool:
    """Have glibc's malloc keep freed blocks for reuse instead of handing them back to the kernel.

    An update frees and re-allocates the same activation sizes every step. By default glibc unmaps blocks
    above its (dynamic) mmap threshold and trims the heap top, so each update faults those pages in again, zeroed
    by the kernel: on curl's batch-128 CPU update 14x more page faults and 10x more system CPU time (`make bench`
    with `--malloc default`). The numbers computed are unchanged. Returns whether every setting took (False off
    glibc, e.g. macOS or musl).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return all(mallopt(param, value) == 1 for param, value in MALLOPT_SETTINGS.values())


def global_rng_state() -> dict:
    state = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_global_rng_state(state: dict) -> None:
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def library_versions() -> dict:
    import dm_control  # lazy: dm_control and mujoco fix the GL backend when imported (after configure_gl)
    import mujoco

    try:
        dmc = version("dm-control")
    except PackageNotFoundError:
        dmc = getattr(dm_control, "__version__", "unknown")
    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "mujoco": mujoco.__version__,
        "dm_control": dmc,
        "numpy": np.__version__,
    }


def cpu_platform() -> str:
    """What the CPU kernels' floating-point sums depend on besides the thread count: the CPU vendor, ATen's
    vector ISA and the torch build, e.g. 'AuthenticAMD AVX2 torch 2.13.0+cpu'. Two machines of one platform
    repeat a run exactly; an AVX2 AMD EPYC and an AVX-512 Xeon part after the first update."""
    vendor = platform.machine()
    with contextlib.suppress(OSError), open("/proc/cpuinfo") as cpuinfo:
        for line in cpuinfo:
            if line.startswith("vendor_id"):
                vendor = line.split(":", 1)[1].strip()
                break
    return f"{vendor} {torch.backends.cpu.get_cpu_capability()} torch {torch.__version__}"


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    processor = platform.processor() or platform.machine()
    return f"cpu ({processor}, {os.cpu_count()} cores, {torch.get_num_threads()} threads)"


def base_meta(device: torch.device) -> dict:
    """Provenance of this process: code version, library versions, device, host, command line."""
    return {
        **git_state(),
        "versions": library_versions(),
        "device": device_name(device),
        "cpu_platform": cpu_platform(),
        "host": socket.gethostname(),
        "argv": portable_argv(sys.argv),
    }

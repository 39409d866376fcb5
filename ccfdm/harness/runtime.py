"""Runtime helpers of every tool: the device and its name, the global random generators (seeding, checkpointed
state), and the provenance of this process (code, library versions, device, host, command line)."""

from __future__ import annotations

import os
import platform
import random
import socket
import sys
from importlib.metadata import PackageNotFoundError, version

import numpy as np
import torch

from ccfdm.harness.records import git_state, portable_argv


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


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
        "host": socket.gethostname(),
        "argv": portable_argv(sys.argv),
    }

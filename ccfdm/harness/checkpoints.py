"""A trained run's checkpoint for evaluation (view, generalize): loaded with its config, the two checked against
each other, and set up to compute as the run did; and a finished run's networks kept as `final_agent.pt`. The
training checkpoint itself is written and read by the run's record (`RunRecord.save_checkpoint`)."""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import OmegaConf

from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.nets import ConvCompute
from ccfdm.harness.provenance import config_fingerprint, run_threads
from ccfdm.harness.run_record import (
    CHECKPOINT_DIR,
    CHECKPOINT_NAME,
    CONFIG_NAME,
    FINAL_AGENT_NAME,
    RunRecord,
    atomic_write,
    read_torch_file,
)


def save_final_agent(run_dir: Path) -> Path | None:
    """A finished run's networks as `final_agent.pt` (no optimizers, no replay), from its last checkpoint, for
    later evaluations (`load_run` reads it where the training checkpoint is gone). None if there is nothing to
    keep (no checkpoint) or it exists already."""
    run_dir = Path(run_dir)
    latest, final = run_dir / CHECKPOINT_DIR / CHECKPOINT_NAME, run_dir / FINAL_AGENT_NAME
    if final.exists() or not latest.exists():
        return None
    state = read_torch_file(latest, map_location="cpu")
    agent = {k: v for k, v in state["agent"].items() if k != "optimizers"}
    # the eval env's RNG state before the last evaluation: its first episode can be replayed (ccfdm.view --final)
    networks = {"fingerprint": state["fingerprint"], "agent": agent, "env_step": state["counters"]["env_step"],
                "last_eval_rng": state.get("last_eval_rng")}
    atomic_write(final, lambda f: torch.save(networks, f))
    return final


class RunLoadError(ValueError):
    """A run directory or checkpoint that cannot be evaluated; the message says why in one line."""


def default_checkpoint(run_dir: Path) -> Path:
    """The training checkpoint if there is one, else a finished campaign run's networks."""
    latest = Path(run_dir) / CHECKPOINT_DIR / CHECKPOINT_NAME
    final = Path(run_dir) / FINAL_AGENT_NAME
    return final if not latest.exists() and final.exists() else latest


def load_run(run_dir: Path, checkpoint: Path | None):
    """The run's resolved config and checkpoint, checked against each other.

    RunLoadError otherwise, its message one line for the user.
    """
    if not run_dir.is_dir():
        raise RunLoadError(f"run directory {run_dir} does not exist")
    config_path = run_dir / CONFIG_NAME
    if not config_path.exists():
        raise RunLoadError(f"{config_path} is missing: not a run directory of `python -m ccfdm.train`")
    ckpt = checkpoint or default_checkpoint(run_dir)
    if not ckpt.exists():
        raise RunLoadError(f"no checkpoint at {ckpt}: the run has not saved one yet "
                           "(train it, or pass --checkpoint PATH)")
    cfg = OmegaConf.load(config_path)
    if cfg.get("agent", {}).get("name") not in agent_names():
        raise RunLoadError(f"{config_path}: unknown agent {cfg.get('agent', {}).get('name')!r}")
    try:
        state = read_torch_file(ckpt, map_location="cpu")
        agent_state = state["agent"]
        counters = state.get("counters") or {"env_step": state["env_step"]}  # final_agent.pt: networks only
    except Exception as exc:
        raise RunLoadError(f"checkpoint {ckpt} is unreadable or not a ccfdm.train checkpoint "
                           f"({type(exc).__name__}: {exc})") from exc
    if agent_state.get("name") != cfg.agent.name:
        raise RunLoadError(f"checkpoint {ckpt} is of agent {agent_state.get('name')!r}, but {config_path} says "
                           f"{cfg.agent.name!r}: pass the checkpoint of this run (--checkpoint) "
                           "or the run directory it belongs to")
    fingerprint = config_fingerprint(OmegaConf.to_container(cfg, resolve=True))
    if state.get("fingerprint") != fingerprint:
        raise RunLoadError(f"checkpoint {ckpt} belongs to another config (fingerprint {state.get('fingerprint')}, "
                           f"{config_path} has {fingerprint}: a different task or settings); "
                           "pass the matching run directory")
    return cfg, state, ckpt, int(counters["env_step"])


def run_like_training(agent, run_dir: Path) -> int | None:
    """Set up a trained run's agent to compute as the run did: its conv trunks on the conv compute recorded in
    its meta.json (chunks and memory format change the summation order), denormals flushed where the run flushed
    them, and torch at the run's recorded thread count, which is returned (None where the run recorded none; the
    caller may restore its own count)."""
    meta = RunRecord(run_dir).meta
    recorded = meta.get("conv_compute")
    if recorded:
        agent.set_conv_compute(ConvCompute(chunk=recorded["chunk"], channels_last=recorded["channels_last"],
                                           autocast=recorded.get("autocast")))
    if meta.get("flush_denormal"):  # as the trainer set it: a denormal flushed or kept can change a result
        torch.set_flush_denormal(True)
    threads = run_threads(meta)
    if threads:
        torch.set_num_threads(threads)
    return threads

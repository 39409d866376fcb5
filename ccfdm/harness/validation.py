"""Config helpers: validation before any compute, agent construction (the resolvers and `compose` are
`ccfdm.harness.hydra_config`, the list of agents `ccfdm.harness.agent_registry`).

Every invalid value raises ValueError naming its field, before an environment or network is built.
"""

from __future__ import annotations

import re
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from ccfdm.harness import compute as compute_lib
from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.agent_schema import typed_agent_config
from ccfdm.harness.envs import configure_gl, split_task
from ccfdm.harness.wandb_sink import validate as validate_wandb


class ConfigError(ValueError):
    """Bad input (a config field, a run dir, a checkpoint that does not fit): one line, exit 2, nothing run."""


def _positive_int(value, field: str, allow_zero: bool = False) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{field}: must be an integer, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{field}: must be {'>= 0' if allow_zero else '> 0'}, got {value}")
    return value


def check_device(name, field: str) -> None:
    """auto, cpu or cuda[:n], and a CUDA device must exist in this torch build (before anything is built)."""
    name = str(name)
    if name in ("auto", "cpu"):
        return
    m = re.fullmatch(r"cuda(?::(\d+))?", name)
    if m is None:
        raise ValueError(f"{field}: must be auto, cpu or cuda[:n], got {name!r}")
    if not torch.cuda.is_available():
        raise ValueError(f"{field}: {name} asked for, but this torch ({torch.__version__}) sees no CUDA device; "
                         "available: cpu")
    index, count = int(m.group(1) or 0), torch.cuda.device_count()
    if index >= count:
        raise ValueError(f"{field}: {name} asked for, but this machine has {count} CUDA device(s): "
                         f"{', '.join(f'cuda:{i}' for i in range(count))}")


def warnings_for(cfg: DictConfig) -> list[str]:
    """Valid but probably unintended settings, said before the run starts."""
    agent_steps = int(cfg.env_steps) // int(cfg.action_repeat)
    if agent_steps <= int(cfg.train.warmup_agent_steps):
        return [f"note: env_steps={cfg.env_steps} is {agent_steps} agent steps at action repeat {cfg.action_repeat}, "
                f"no more than train.warmup_agent_steps={cfg.train.warmup_agent_steps}: the run makes no update "
                "(a random policy)"]
    return []


def validate(cfg: DictConfig) -> list[str]:
    """Check every field the run depends on; the first problem raises ValueError naming it. Returns the notes on
    valid but probably unintended settings (`warnings_for`), said before the run starts."""
    if cfg.env.gl not in ("auto", "egl", "osmesa"):
        raise ValueError(f"env.gl: must be auto, egl or osmesa, got {cfg.env.gl!r}")
    configure_gl(None if cfg.env.gl == "auto" else cfg.env.gl)  # before dm_control is imported
    split_task(cfg.task)  # unknown task -> lists valid ones
    if cfg.agent.get("name") not in agent_names():
        raise ValueError(f"agent: unknown agent {cfg.agent.get('name')!r}; valid agents: {', '.join(agent_names())}")
    _positive_int(cfg.seed, "seed", allow_zero=True)
    ar = _positive_int(cfg.action_repeat, "action_repeat")
    budget = _positive_int(cfg.env_steps, "env_steps")
    if budget % ar:
        raise ValueError(f"env_steps: {budget} is not a multiple of action_repeat {ar}")
    own = cfg.agent.get("action_repeat")  # an agent on its own protocol counts its steps at its own repeat
    if own is not None and own != ar:
        raise ValueError(f"action_repeat: {ar}, but agent {cfg.agent.name} runs at agent.action_repeat={own} (its "
                         f"protocol); give both (action_repeat={ar} agent.action_repeat={ar}) for another repeat")
    t, e = cfg.train, cfg.env
    batch = typed_agent_config(cfg.agent).batch_size  # every agent.* field: types, ranges, combinations
    cap = _positive_int(t.replay_capacity, "train.replay_capacity")
    if cap < batch:
        raise ValueError(f"train.replay_capacity: {cap} is smaller than agent.batch_size {batch}")
    every = _positive_int(t.eval_every_env_steps, "train.eval_every_env_steps")
    if every % ar:
        raise ValueError(f"train.eval_every_env_steps: {every} is not a multiple of action_repeat {ar}")
    if budget % every:
        raise ValueError(f"train.eval_every_env_steps: {every} does not divide the budget env_steps={budget}")
    _positive_int(t.eval_episodes, "train.eval_episodes")
    _positive_int(t.checkpoint_every_env_steps, "train.checkpoint_every_env_steps")
    minutes = t.get("checkpoint_every_minutes")
    if minutes is not None and (isinstance(minutes, bool) or not isinstance(minutes, (int, float)) or minutes <= 0):
        raise ValueError(f"train.checkpoint_every_minutes: must be a number > 0 or null, got {minutes!r}")
    _positive_int(t.warmup_agent_steps, "train.warmup_agent_steps")  # >= 1: the first update needs data
    _positive_int(t.log_every_updates, "train.log_every_updates")
    _positive_int(e.frame_stack, "env.frame_stack")
    if e.shadow_size is not None:
        _positive_int(e.shadow_size, "env.shadow_size")
    compute_lib.validate(cfg.compute)
    validate_wandb(cfg)
    check_device(cfg.device, "device")
    if t.replay_device != "auto":
        check_device(t.replay_device, "train.replay_device")
    run_dir = Path(str(cfg.run_dir))
    if run_dir.exists() and not run_dir.is_dir():
        raise ValueError(f"run_dir: {run_dir} is a file, not a directory")
    return warnings_for(cfg)


def instantiate_agent(cfg: DictConfig, obs_shape, action_shape, device):
    """The agent `cfg.agent` names, built from its typed settings (validated by `typed_agent_config`)."""
    config = typed_agent_config(cfg.agent)
    return hydra.utils.get_class(config._target_)(tuple(obs_shape), tuple(action_shape), device, config)

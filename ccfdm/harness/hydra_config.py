"""The suite's Hydra config without torch: its resolvers and `compose` (what `python -m ccfdm.train` would run).

The trainer, the sweeps and the analysis (which composes presets to read run records by) share it; validation
and agent construction, which need torch, are `ccfdm.harness.validation`.
"""

from __future__ import annotations

from pathlib import Path

from hydra import compose as hydra_compose
from hydra import initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from ccfdm.harness.ablations import ablations
from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.benchmark import PAPER_TASKS, action_repeat_for
from ccfdm.harness.run_record import run_dir_for

CONFIG_DIR = Path(__file__).resolve().parents[1] / "config"


def method_label(agent_name: str, ablation: str | None, precision: str = "fp32") -> str:
    """The label runs are grouped by in the tables: the agent preset, plus its ablation if any, plus
    `+bf16` for lower-precision conv passes."""
    label = agent_name if not ablation else f"{agent_name}+{ablation}"
    return label if precision in (None, "fp32") else f"{label}+{precision}"


def _by_task(task: str, overrides, default):
    """${by_task:${task},{cheetah_run:2e-4},1e-3}: a per-task value with a default."""
    return overrides.get(task, default) if overrides else default


def register_resolvers() -> None:
    for name, fn in {
        "protocol_action_repeat": action_repeat_for,
        "method_label": method_label,
        "by_task": _by_task,
        "agent_list": lambda: ", ".join(agent_names()),
        "paper_tasks": lambda: list(PAPER_TASKS),  # the protocol's six tasks (sweeps/_common.yaml)
        "ablation_table": ablations,           # config/ablations.yaml (sweeps/_common.yaml)
        "run_dir_for": run_dir_for,            # the one run-directory layout (config.yaml's default run_dir)
        "tiny_render_size": lambda augmentation: 64 if augmentation == "crop" else 56,  # profile=tiny
    }.items():
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


register_resolvers()


def compose(overrides: list[str] | None = None) -> DictConfig:
    """The config `python -m ccfdm.train <overrides>` would run (Hydra's compose API)."""
    overrides = list(overrides or [])
    for o in overrides:
        if o.startswith("agent=") and o.split("=", 1)[1] not in agent_names():
            raise ValueError(f"agent: unknown agent {o.split('=', 1)[1]!r}; valid agents: {', '.join(agent_names())}")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=overrides)

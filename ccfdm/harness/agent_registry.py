"""The agents of the suite: one file each in ccfdm/config/agent/ (plus the class its `_target_` names).

The one list of agents: the paper grid, the analysis' default columns, the bench and `--help` read it
here (what else adding an agent takes: the README's "Where to change what"). Standard library only.
"""

from __future__ import annotations

from pathlib import Path

AGENT_CONFIG_DIR = Path(__file__).resolve().parents[1] / "config" / "agent"
FOCUS_AGENT = "ccfdm"  # the method under study: first in every list, the table's comparisons are of its presets


def agent_names() -> list[str]:
    """Every agent config (files starting with `_` are shared parts), the focus agent first, then by name."""
    names = sorted(p.stem for p in AGENT_CONFIG_DIR.glob("*.yaml") if not p.stem.startswith("_"))
    return sorted(names, key=lambda n: n != FOCUS_AGENT)


def agent_class(name: str) -> str:
    """The class an agent's config file names: its own top-level `_target_` (every agent file sets one)."""
    path = AGENT_CONFIG_DIR / f"{name}.yaml"
    for line in path.read_text().splitlines():
        if line.startswith("_target_:"):
            return line.partition(":")[2].partition("#")[0].strip()
    raise ValueError(f"{path}: names no _target_ (the agent's class)")


def own_protocol_agents() -> list[str]:
    """Agents that run a protocol of their own (their config fixes `action_repeat`, e.g. drqv2: DrQ-v2's), not the
    suite's per-task one: the tables set their runs beside the published curves of that protocol, not in Table 1's
    columns."""
    return [name for name in agent_names()
            if any(line.startswith("action_repeat:") for line in (AGENT_CONFIG_DIR / f"{name}.yaml").read_text()
                   .splitlines())]


def focus_agents() -> list[str]:
    """The presets of the method under study: the agents whose config names the focus agent's class (the
    paper's `ccfdm` and the official code's `ccfdm_code`), in the registry's order."""
    focus_class = agent_class(FOCUS_AGENT)
    return [name for name in agent_names() if agent_class(name) == focus_class]

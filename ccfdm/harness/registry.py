"""The agents of the suite: one file each in ccfdm/config/agent/ (plus the class its `_target_` names).

The one list of agents: the paper grid, the analysis' default columns, the bench and `--help` read it
here, so adding an agent is one config file and one class, and nothing else. Standard library only.
"""

from __future__ import annotations

from pathlib import Path

AGENT_CONFIG_DIR = Path(__file__).resolve().parents[1] / "config" / "agent"
FOCUS_AGENT = "ccfdm"  # the method under study: first in every list, the table's comparisons are against it


def agent_names() -> list[str]:
    """Every agent config (files starting with `_` are shared parts), the focus agent first, then by name."""
    names = sorted(p.stem for p in AGENT_CONFIG_DIR.glob("*.yaml") if not p.stem.startswith("_"))
    return sorted(names, key=lambda n: n != FOCUS_AGENT)

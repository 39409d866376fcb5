"""The one table of ablations (`ccfdm/config/ablations.yaml`): label -> the agent overrides it stands for.

Labels compose with "+" (`batch_size_128+schedule_merged`). The sweeps expand method labels with it, the config
offers it to sweep specs (`${ablation_table:}`), and `ccfdm.harness.method_labels` reads it to tell which preset a
recorded config is.
"""

from __future__ import annotations

import functools
from pathlib import Path

from omegaconf import OmegaConf

ABLATIONS_FILE = Path(__file__).resolve().parents[1] / "config" / "ablations.yaml"


@functools.lru_cache(maxsize=1)
def _ablation_table() -> dict[str, tuple[str, ...]]:
    table = OmegaConf.to_container(OmegaConf.load(ABLATIONS_FILE))
    return {str(k): tuple(str(o) for o in v) for k, v in table.items()}


def ablations() -> dict[str, list[str]]:
    """Ablation label -> its `agent.<field>=<value>` overrides."""
    return {k: list(v) for k, v in _ablation_table().items()}


def split_label(ablation: str | None) -> list[str]:
    """'batch_size_128+schedule_merged' -> ['batch_size_128', 'schedule_merged']; None -> []."""
    return [part for part in (ablation or "").split("+") if part]


def ablation_overrides(ablation: str | None) -> list[str]:
    """The agent overrides of a (possibly composed) ablation label; ValueError naming an unknown part."""
    table = _ablation_table()
    out = []
    for part in split_label(ablation):
        if part not in table:
            raise ValueError(f"ablation: unknown ablation {part!r}; valid ablations: {', '.join(sorted(table))}")
        out.extend(table[part])
    return out


def override_values(overrides) -> dict[str, object]:
    """'agent.batch_size=128' -> {'batch_size': 128} (values parsed by OmegaConf's YAML, as in a config file).
    Deletions ('~agent.curl_weight': a setting the ablation makes dead, left out) set no value and are skipped."""
    values = {}
    for o in overrides:
        if o.startswith("~"):
            continue
        key, _, value = o.partition("=")
        values[key.removeprefix("agent.")] = OmegaConf.create(f"value: {value}").value
    return values

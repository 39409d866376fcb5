"""What a method label stands for, and whether a run's recorded config still is that.

A method label is `<agent>[+<ablation>...][+bf16]`: the agent's preset (its config file) with the agent
overrides of each ablation (`ccfdm/config/ablations.yaml`, the one table of ablations; the sweeps read it
too). Presets change (a default moves to follow the paper more closely), and a committed run keeps the
label it was launched under. So the tables group runs by the label their config earns now
(`config_label`): the run's agent section is compared with its label's preset composed today; where the
two differ only by what another ablation sets, the run is relabelled with that ablation (a
`ccfdm+batch_size_128` run trained when `merged` was the default reads `ccfdm+batch_size_128+schedule_merged`),
and otherwise it is refused with the fields named. No cell averages runs of two presets.

    label, reason = config_label(meta, config)   # (label, None) or (None, why it is refused)
"""

from __future__ import annotations

import functools

from omegaconf import OmegaConf

from ccfdm.harness.ablations import ablation_overrides, ablations, override_values, split_label
from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.hydra_config import compose


@functools.cache
def preset_agent(agent: str, ablation: str | None, task: str) -> dict:
    """The resolved agent section that `ccfdm.train agent=<agent> task=<task>` with the ablation's overrides
    composes today."""
    cfg = compose([f"agent={agent}", f"task={task}", *ablation_overrides(ablation), "run_dir=_"])
    return OmegaConf.to_container(cfg.agent, resolve=True)


def agent_drift(run_agent: dict, preset: dict) -> dict[str, tuple]:
    """Fields whose value in the run's config differs from the preset's: {field: (run, preset)}. Fields the run's
    config lacks are left out: they were added after it trained, with its behaviour as their default. So are
    fields the preset lacks: left out since, as settings that had no effect in that combination."""
    def same(a, b):
        return list(a) == list(b) if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) else a == b
    return {k: (run_agent[k], v) for k, v in preset.items() if k in run_agent and not same(run_agent[k], v)}


def explaining_ablations(drift: dict[str, tuple], own: str | None = None) -> list[str] | None:
    """Ablations whose overrides together set exactly the drifted fields to the run's values, or None. None
    also where a drifted field is one the run's own ablation `own` sets (that would be another ablation)."""
    fixed = set(override_values(ablation_overrides(own)))
    if fixed & set(drift):
        return None
    chosen, covered = [], set()
    for name, overrides in ablations().items():
        values = override_values(overrides)
        if values and all(k in drift and drift[k][0] == v for k, v in values.items()):
            chosen.append(name)
            covered |= set(values)
    return chosen if covered == set(drift) else None


def config_label(meta: dict, config: dict | None) -> tuple[str | None, str | None]:
    """The method label a run's config earns today: (label, None), or (None, why the run is refused).

    Runs whose config has no agent section, or whose agent is not in the registry, keep meta.json's label
    (there is no preset to hold them against)."""
    method = str(meta.get("method"))
    agent_cfg = (config or {}).get("agent")
    agent = meta.get("agent") or method.partition("+")[0]
    if not isinstance(agent_cfg, dict) or agent not in agent_names():
        return method, None
    ablation = meta.get("ablation")
    try:
        preset = preset_agent(agent, ablation, str(meta.get("task")))
    except ValueError as err:
        return None, f"its label {method} names no preset today ({err})"
    drift = agent_drift(agent_cfg, preset)
    if not drift:
        return method, None
    extra = explaining_ablations(drift, ablation)
    if extra is None:
        fields = ", ".join(f"agent.{k} ({a!r}, preset {b!r})" for k, (a, b) in sorted(drift.items()))
        return None, f"config no longer matches the preset of {method}: {fields}"
    precision = method.rsplit("+", 1)[1] if method.endswith("+bf16") else None
    label = "+".join([agent, *split_label(ablation), *extra]) + (f"+{precision}" if precision else "")
    return label, None

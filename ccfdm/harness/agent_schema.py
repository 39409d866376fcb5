"""The agents' typed configs: every field's type and range, declared once and checked once, before compute.

The values, each beside its source, are the agent's YAML file (ccfdm/config/agent/); a dataclass here says what
each field may hold. `typed_agent_config(cfg.agent)` merges the composed node into the agent's dataclass (an
OmegaConf structured config: a wrong type or an unknown key names its field), then `check()` tests the ranges and
the combinations; the agent is built from that object, so no constructor checks a field again. The run's
`config.yaml` (and its fingerprint) stays the composed YAML: the typed object is what the agent reads.

An agent class names its dataclass in `Config`; a method that adds fields subclasses `SACConfig` next to its agent
(`RepresentationConfig` where it trains its encoder by a loss of its own: `ccfdm/agent.py`, `baselines/curl.py`), a
baseline that fixes a field names it in `pinned`. A method that is not SAC subclasses
`AgentConfig`, the fields every agent has, with fields of its own (DrQ-v2: `baselines/drqv2.py`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import ClassVar

import hydra
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ccfdm.harness.augment import AUGMENTATIONS, CROP_OFFSETS
from ccfdm.harness.nets import CONV_INITS, TANH_LOG_DETS

# The order of the steps of an update with a representation loss: CCFDM (ccfdm/agent.py) has one update function
# for each, CURL pins `code`; the conv passes each costs: docs/presets.md.
SCHEDULES = ("code", "aux_first", "merged")


def one_of(*choices: str, optional: bool = False) -> dict:
    """Field metadata: the value must be one of `choices` (`optional`: or None, its default, meaning left out)."""
    return _field(optional, choices=tuple(choices))


def at_least(low: float, optional: bool = False) -> dict:
    """Field metadata: the value must be >= `low` (integers: `at_least(1)` is "positive")."""
    return _field(optional, low=low)


def above(low: float, optional: bool = False) -> dict:
    """Field metadata: the value must be > `low`."""
    return _field(optional, above=low)


def within(low: float, high: float, low_open: bool = True, optional: bool = False) -> dict:
    """Field metadata: the value must be in (low, high] (or [low, high] with `low_open=False`)."""
    return _field(optional, interval=(low, high, low_open))


def _field(optional: bool, **meta):
    """A required field, or (`optional`) one a config may leave out: None, its default, which no range applies to
    (a setting some combination of others makes dead; the agent's `check` says when it must be set)."""
    return field(default=None, metadata=meta) if optional else field(metadata=meta)


def _check_field(name: str, value, meta) -> None:
    """One field against its metadata; the message names `agent.<field>`. None is a field left out."""
    key = f"agent.{name}"
    if value is None:
        return
    if "choices" in meta and value not in meta["choices"]:
        raise ValueError(f"{key}: {value!r} is not one of {', '.join(meta['choices'])}")
    if "low" in meta and not value >= meta["low"]:
        raise ValueError(f"{key}: must be >= {meta['low']}, got {value}")
    if "above" in meta and not value > meta["above"]:
        raise ValueError(f"{key}: must be > {meta['above']}, got {value}")
    if "interval" in meta:
        low, high, low_open = meta["interval"]
        if not ((low < value if low_open else low <= value) and value <= high):
            raise ValueError(f"{key}: must be in {'(' if low_open else '['}{low}, {high}], got {value}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{key}: must be finite, got {value}")


@dataclass
class AgentConfig:
    """What every agent's settings hold: its class and its name; the checks every dataclass runs."""

    _target_: str  # the agent class
    name: str

    # What an agent's paper fixes, {field: (value, why)}: a baseline's dataclass sets it (e.g. rad's crop).
    pinned: ClassVar[dict[str, tuple[object, str]]] = {}

    def check(self) -> None:
        """Every field's range, then what the agent pins; the first problem raises ValueError naming it."""
        for f in fields(self):
            _check_field(f.name, getattr(self, f.name), f.metadata)
        for name, (value, why) in self.pinned.items():
            if getattr(self, name) != value:
                raise ValueError(f"agent.{name}: {why}, got {getattr(self, name)!r}")


@dataclass
class SACConfig(AgentConfig):
    """The SAC core's settings (values and sources: ccfdm/config/agent/_sac_core.yaml)."""

    obs_type: str = one_of("pixels", "state")
    render_size: int = at_least(1)
    crop_size: int = at_least(1)
    augmentation: str = one_of(*AUGMENTATIONS)
    crop_offsets: str = one_of(*CROP_OFFSETS)
    conv_init: str = one_of(*CONV_INITS)
    tanh_log_det: str = one_of(*TANH_LOG_DETS)
    batch_size: int = at_least(1)
    discount: float = within(0, 1, low_open=False)  # 0: the TD target is the reward alone
    hidden_dim: int = at_least(1)
    feature_dim: int = at_least(1)
    encoder_tanh: bool = field()
    actor_lr: float = above(0)
    critic_lr: float = above(0)
    actor_betas: tuple[float, float] = field()
    critic_betas: tuple[float, float] = field()
    alpha_lr: float = above(0)
    alpha_betas: tuple[float, float] = field()
    init_temperature: float = above(0)
    actor_log_std_min: float = field()
    actor_log_std_max: float = field()
    actor_update_every: int = at_least(1)
    target_update_every: int = at_least(1)
    critic_tau: float = within(0, 1)
    encoder_tau: float = within(0, 1)
    num_target_augs: int = at_least(1)  # DrQ's K
    num_q_augs: int = at_least(1)  # DrQ's M

    def check(self) -> None:
        """Every field's range, what the agent pins, then the combinations; the first problem raises ValueError
        naming it."""
        super().check()
        for name in ("actor_betas", "critic_betas", "alpha_betas"):
            betas = getattr(self, name)
            if len(betas) != 2 or not all(0 <= b < 1 for b in betas):
                raise ValueError(f"agent.{name}: must be two numbers in [0, 1), got {list(betas)}")
        if not self.actor_log_std_min < self.actor_log_std_max:
            raise ValueError(f"agent.actor_log_std_min: {self.actor_log_std_min} must be below "
                             f"agent.actor_log_std_max {self.actor_log_std_max}")
        if self.obs_type == "pixels" and self.augmentation != "crop" and self.render_size != self.crop_size:
            raise ValueError(f"agent.crop_size: {self.crop_size} must equal agent.render_size {self.render_size} "
                             f"without random crops (augmentation {self.augmentation})")
        if self.obs_type == "pixels" and self.augmentation == "crop" and self.render_size < self.crop_size:
            raise ValueError(f"agent.render_size: {self.render_size} is smaller than agent.crop_size {self.crop_size}")


@dataclass
class RepresentationConfig(SACConfig):
    """The SAC core's settings and those of an auxiliary representation loss on its encoder (CURL, CCFDM; values
    and sources: ccfdm/config/agent/_representation.yaml): its optimizers, how often it steps and in what order."""

    aux_update_every: int = at_least(1)
    aux_lr: float = above(0)
    update_schedule: str = one_of(*SCHEDULES)
    double_encoder_step: bool = field()

    def check(self) -> None:
        super().check()
        if self.double_encoder_step and self.update_schedule == "merged":
            raise ValueError("agent.double_encoder_step: needs a sequential update_schedule (code or aux_first); "
                             "under merged the critic's optimizer steps the encoder")


def config_class(agent_node) -> type[AgentConfig]:
    """The dataclass of the agent that `agent_node._target_` names (its class attribute `Config`)."""
    return getattr(hydra.utils.get_class(str(agent_node["_target_"])), "Config", SACConfig)


def typed_agent_config(agent_node: DictConfig | dict) -> AgentConfig:
    """The agent's settings as its typed, checked dataclass; ValueError naming `agent.<field>` otherwise."""
    cls = config_class(agent_node)
    try:  # resolved first: the node's interpolations (${task}) refer to the whole config
        values = OmegaConf.to_container(agent_node, resolve=True) if isinstance(agent_node, DictConfig) else agent_node
        merged = OmegaConf.merge(OmegaConf.structured(cls), values)
        config = OmegaConf.to_object(merged)
    except OmegaConfBaseException as e:  # a wrong type, a missing or unknown key: name the field
        key = f"agent.{e.full_key}" if getattr(e, "full_key", None) else "agent"
        if type(e).__name__ == "ConfigKeyError":
            raise ValueError(f"{key}: not a setting of {cls.__module__}.{cls.__name__}") from None
        raise ValueError(f"{key}: {str(getattr(e, 'msg', e)).splitlines()[0]}") from None
    # OmegaConf fills tuple fields with lists; the agent reads tuples
    for f in fields(config):
        if isinstance(getattr(config, f.name), list):
            setattr(config, f.name, tuple(getattr(config, f.name)))
    config.check()
    return config

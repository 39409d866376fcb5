"""SAC-state: Soft Actor-Critic (Haarnoja et al., 2018) on proprioceptive states, the upper bound.

Relative to the SAC core: state observations (the flattened dm_control observation dict),
identity encoder and actor head, so both nets are the 1024x2 MLPs alone.
"""

from dataclasses import dataclass
from typing import ClassVar

from ccfdm.harness.agent_schema import SACConfig
from ccfdm.harness.sac import SACAgent


@dataclass
class SACStateConfig(SACConfig):
    pinned: ClassVar[dict[str, tuple[object, str]]] = {"obs_type": ("state", "sac_state needs state observations")}


class SACStateAgent(SACAgent):
    Config = SACStateConfig

"""SAC-state: Soft Actor-Critic (Haarnoja et al., 2018) on proprioceptive states, the upper bound.

Relative to the SAC core: state observations (the flattened dm_control observation dict),
identity encoder and actor head, so both nets are the 1024x2 MLPs alone.
"""

from dataclasses import dataclass

from ccfdm.harness.agent_config import SACConfig
from ccfdm.harness.sac import SACAgent


@dataclass
class SACStateConfig(SACConfig):
    def check(self) -> None:
        super().check()
        if self.obs_type != "state":
            raise ValueError(f"agent.obs_type: sac_state needs state observations, got {self.obs_type!r}")


class SACStateAgent(SACAgent):
    Config = SACStateConfig

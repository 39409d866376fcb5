"""SAC-state: Soft Actor-Critic (Haarnoja et al., 2018) on proprioceptive states, the upper bound.

Relative to the SAC core: state observations (the flattened dm_control observation dict),
identity encoder and actor head, so both nets are the 1024x2 MLPs alone.
"""

from ccfdm.harness.sac import SACAgent


class SACStateAgent(SACAgent):
    @staticmethod
    def validate_config(a) -> None:
        if a.obs_type != "state":
            raise ValueError(f"agent.obs_type: sac_state needs state observations, got {a.obs_type!r}")

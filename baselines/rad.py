"""RAD: Reinforcement Learning with Augmented Data (Laskin et al., NeurIPS 2020), random crop.

Relative to the SAC core: nothing but the augmentation, an independent random 100 -> 84 crop of
obs and next_obs per sample (CURL without its contrastive loss). Settings in agent/rad.yaml.
"""

from ccfdm.harness.sac import SACAgent


class RADAgent(SACAgent):
    @staticmethod
    def validate_config(a) -> None:
        if a.augmentation != "crop":
            raise ValueError(f"agent.augmentation: rad is the random-crop agent, got {a.augmentation!r}")

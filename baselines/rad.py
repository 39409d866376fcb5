"""RAD: Reinforcement Learning with Augmented Data (Laskin et al., NeurIPS 2020), random crop.

Relative to the SAC core: nothing but the augmentation, an independent random 100 -> 84 crop of
obs and next_obs per sample (CURL without its contrastive loss). Settings in agent/rad.yaml.
"""

from dataclasses import dataclass
from typing import ClassVar

from ccfdm.harness.agent_schema import SACConfig
from ccfdm.harness.sac import SACAgent


@dataclass
class RADConfig(SACConfig):
    pinned: ClassVar[dict[str, tuple[object, str]]] = {"augmentation": ("crop", "rad is the random-crop agent")}


class RADAgent(SACAgent):
    Config = RADConfig

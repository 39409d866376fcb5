"""SAC-pixel: Soft Actor-Critic (Haarnoja et al., 2018) on raw pixels, no augmentation.

The paper's "SAC-Pixel" column. Relative to the SAC core: nothing but the settings in
`ccfdm/config/agent/sac_pixel.yaml` (84x84 frames rendered directly, augmentation none).
"""

from dataclasses import dataclass
from typing import ClassVar

from ccfdm.harness.agent_schema import SACConfig
from ccfdm.harness.sac import SACAgent


@dataclass
class SACPixelConfig(SACConfig):
    pinned: ClassVar[dict[str, tuple[object, str]]] = {
        "augmentation": ("none", "sac_pixel uses no augmentation (RAD and DrQ augment)")}


class SACPixelAgent(SACAgent):
    Config = SACPixelConfig

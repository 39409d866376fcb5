"""SAC-pixel: Soft Actor-Critic (Haarnoja et al., 2018) on raw pixels, no augmentation.

The paper's "SAC-Pixel" column. Relative to the SAC core: nothing but the settings in
`ccfdm/config/agent/sac_pixel.yaml` (84x84 frames rendered directly, augmentation none).
"""

from ccfdm.harness.sac import SACAgent


class SACPixelAgent(SACAgent):
    @staticmethod
    def validate_config(a) -> None:
        if a.augmentation != "none":
            raise ValueError(f"agent.augmentation: sac_pixel uses no augmentation, got {a.augmentation!r} "
                             "(that is RAD/DrQ)")

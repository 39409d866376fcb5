"""DrQ: Image Augmentation Is All You Need (Kostrikov, Yarats & Fergus, ICLR 2021).

Relative to the SAC core: 84x84 frames with random shift (replicate-pad 4, random 84 crop);
the TD target is the mean over K shifts of next_obs and the critic loss sums over M shifts of
obs (K = M = 2 by default, K = M = 1 allowed: close to RAD); actor and temperature use the first
shift; tanh at the end of the encoder head; temperature lr 1e-3 with betas (0.9, 0.999). The K/M
averaging itself lives in the core (`num_target_augs`, `num_q_augs`).
"""

from dataclasses import dataclass
from typing import ClassVar

from ccfdm.harness.agent_schema import SACConfig
from ccfdm.harness.sac import SACAgent


@dataclass
class DrQConfig(SACConfig):
    pinned: ClassVar[dict[str, tuple[object, str]]] = {"augmentation": ("shift", "drq uses random shift")}


class DrQAgent(SACAgent):
    Config = DrQConfig

"""CCFDM benchmark suite: SAC from pixels on the DeepMind Control Suite.

The harness (environments, replay, augmentation, the SAC core, the training loop and run
records) lives here; agents are small deltas on `ccfdm.harness.sac.SACAgent`.
"""

__version__ = "0.1.0"

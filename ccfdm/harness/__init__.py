"""The harness every method runs on: the SAC core (`sac`), networks (`nets`), the losses methods share
(`losses`), augmentations, the replay buffer, environments and the protocol, run records, the config
(`cfg`) and conv compute, runtime helpers. It imports no method."""

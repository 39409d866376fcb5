"""The tests' small real configuration: the `tiny` profile (ccfdm/config/profile/tiny.yaml) on cartpole_swingup."""


def tiny_overrides(run_dir, *overrides, agent="sac_pixel", env_steps=1000) -> list[str]:
    """The command line of the tiny configuration, as `python -m ccfdm.train` takes it."""
    return ["profile=tiny", f"agent={agent}", "task=cartpole_swingup", "seed=3", f"env_steps={env_steps}",
            f"run_dir={run_dir}", "train.progress=false", *overrides]


def make_tiny_cfg(run_dir, *overrides, agent="sac_pixel", env_steps=1000):
    from ccfdm.harness.hydra_config import compose

    return compose(tiny_overrides(run_dir, *overrides, agent=agent, env_steps=env_steps))

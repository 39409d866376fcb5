"""The tests' small real configuration: the `tiny` profile (ccfdm/config/profile/tiny.yaml) on cartpole_swingup."""


def make_tiny_cfg(run_dir, *overrides, agent="sac_pixel", env_steps=1000):
    from ccfdm.harness.hydra_config import compose

    base = ["profile=tiny", f"agent={agent}", "task=cartpole_swingup", "seed=3", f"env_steps={env_steps}",
            f"run_dir={run_dir}", "train.progress=false"]
    return compose(base + list(overrides))

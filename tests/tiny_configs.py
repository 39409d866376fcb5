"""Small real configurations for CPU tests (short budgets, small batches: fast, not meaningful scores)."""

# 64x64 frames cropped to 56 and a 1024 shadow map render several times faster than the protocol's
# 100x100; the code paths are the same.
FAST_PIXELS = ["agent.render_size=64", "agent.crop_size=56", "env.shadow_size=1024"]


def make_tiny_cfg(run_dir, *overrides, agent="sac_pixel", env_steps=1000, fast=True):
    base = [
        f"agent={agent}", "task=cartpole_swingup", "seed=3", f"env_steps={env_steps}",
        f"run_dir={run_dir}", "agent.batch_size=8", "train.warmup_agent_steps=40",
        "train.eval_every_env_steps=1000", "train.eval_episodes=1", "train.checkpoint_every_env_steps=1000",
        "train.log_every_updates=20", "train.replay_capacity=2000", "train.progress=false",
    ]
    if fast and agent != "sac_state":
        same_size = agent in ("sac_pixel", "drq")  # no random crop: the network sees the rendered size
        base += ["agent.render_size=56", "agent.crop_size=56", "env.shadow_size=1024"] if same_size else FAST_PIXELS
    from ccfdm.cfg import compose

    return compose(base + list(overrides))



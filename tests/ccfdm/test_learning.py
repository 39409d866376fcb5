"""A short learning check on CPU, honest about its budget: no scores (a CPU cannot afford the
100k-step runs), but each learning signal must move the right way on real dm_control frames, so a
sign error in the actor loss, the critic target or a contrastive loss fails here."""

import numpy as np
import pytest
import torch

from ccfdm.harness.envs import DMCEnv
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.replay import FixedBatchReplay, FrameReplay
from ccfdm.harness.validation import instantiate_agent


@pytest.fixture(scope="module")
def real_batch():
    env = DMCEnv("cartpole_swingup", action_repeat=8, seed=0, image_size=64, shadow_size=1024)
    replay = FrameReplay(200, env.spec.frame_shape, np.uint8, env.spec.action_shape, 3, seed=0)
    rng = np.random.default_rng(0)
    env.reset()
    replay.add_first(env.last_frame)
    for _ in range(60):
        a = rng.uniform(-1, 1, 1).astype(np.float32)
        _, r, done, d = env.step(a)
        replay.add(a, r, d, env.last_frame)
    return replay.sample(32)


def make(name, *over):
    cfg = compose([f"agent={name}", "task=cartpole_swingup", "agent.crop_size=56", "agent.hidden_dim=128",
                   "agent.batch_size=32", *over])
    torch.manual_seed(0)
    return instantiate_agent(cfg, (9, 64, 64), (1,), "cpu")


# ccfdm_code's h and g keep PyTorch's default init (as the official code): its FDM predictions start near
# zero, the loss sits at chance (ln 32) for about 25 contrastive steps, then falls (3.57 -> 3.04 by 40).
@pytest.mark.parametrize("name, loss_key, updates", [("ccfdm", "aux_loss", 24), ("ccfdm_code", "fdm_infonce", 80),
                                                      ("curl", "curl_infonce", 24)])
def test_contrastive_loss_falls_on_real_frames(real_batch, name, loss_key, updates):
    agent = make(name)
    replay = FixedBatchReplay(real_batch)
    losses = [float(agent.update(replay, 0).get(loss_key, np.nan)) for _ in range(updates)]
    losses = [x for x in losses if np.isfinite(x)]
    start, end = np.mean(losses[:2]), np.mean(losses[-2:])
    assert end < start - 0.1, f"{name} {loss_key}: {start:.3f} -> {end:.3f}"


def test_actor_step_raises_the_value_of_its_actions(real_batch):
    agent = make("rad", "agent.critic_lr=1e-9", "agent.actor_update_every=1")
    replay = FixedBatchReplay(real_batch)

    def policy_value():
        with torch.no_grad():
            conv = agent.critic.encoder.trunk(agent._net_input(real_batch.obs))
            mu, _, _, _ = agent.actor(conv, sample=False)
            return float(torch.min(*agent.critic.q_from_conv(conv, mu)).mean())

    before = policy_value()
    for _ in range(15):
        agent.update(replay, 0)
    assert policy_value() > before


def test_critic_fits_rewards_on_real_frames(real_batch):
    agent = make("sac_pixel", "agent.render_size=64", "agent.crop_size=64", "agent.discount=0.0")
    replay = FixedBatchReplay(real_batch)
    first = float(agent.update(replay, 0)["critic_loss"])
    for _ in range(30):
        last = float(agent.update(replay, 0)["critic_loss"])
    assert last < 0.5 * first, "with discount 0 the critic regresses the reward; its loss must fall"


@pytest.mark.integration
def test_sac_state_learns_cartpole_swingup_within_20k_env_steps(tmp_path):
    """The whole loop learns: SAC-state on cartpole_swingup, 1000 warm-up + 1500 update steps (20k env steps at
    action repeat 8), on one CPU thread (the result depends on the thread count and the CPU platform). Measured on
    an AVX-512 Xeon (3 evaluation episodes): seed 1 reaches 242 and seed 2 176, and the same runs with the actor
    loss's sign flipped reach 75 and 75; the untrained deterministic policy scores ~0. At 10k env steps the two
    overlapped there (seed 2: 65 against 75 flipped), so the check trains 20k."""
    import csv

    from ccfdm.harness.loop import run

    threads = torch.get_num_threads()
    torch.set_num_threads(1)

    cfg = compose(["agent=sac_state", "task=cartpole_swingup", "seed=1", "env_steps=20000",
                   "train.eval_every_env_steps=20000", "train.eval_episodes=3", "train.eval_at_start=false",
                   "train.progress=false", f"run_dir={tmp_path / 'learn'}"])
    try:
        run(cfg)
    finally:
        torch.set_num_threads(threads)
    rows = list(csv.DictReader((tmp_path / "learn" / "eval.csv").read_text().splitlines()))
    assert float(rows[-1]["mean_return"]) > 130.0, "between the flipped actor's 75 and the healthy runs' 176-242"

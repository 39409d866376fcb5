"""The SAC core on fixed batches: the critic learns, the actor never moves the conv, EMA arithmetic."""

import copy
import dataclasses
import functools

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from ccfdm.harness.agent_schema import typed_agent_config
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.nets import soft_update
from ccfdm.harness.replay import FixedBatchReplay
from ccfdm.harness.sac import SACAgent

OBS = (9, 56, 56)


@pytest.fixture
def fixed_batch(random_batch):
    """fixed_batch(seed=0): 16 random transitions (actions in [-1, 1), rewards in [0, 1))."""
    return functools.partial(random_batch, batch_size=16, obs_shape=OBS)


def make_agent(**kw):
    """The SAC core with its config's settings (ccfdm/config/agent/_sac_core.yaml), small and without augmentation."""
    torch.manual_seed(0)
    args = OmegaConf.to_container(compose(["agent=sac_pixel"]).agent, resolve=True)
    args.update(_target_="ccfdm.harness.sac.SACAgent", name="sac", render_size=56, crop_size=56, augmentation="none",
                hidden_dim=64, batch_size=16)
    # `kw` may leave the valid range on purpose (critic_lr=0 freezes the critic): replace skips the check
    return SACAgent(OBS, (1,), "cpu", dataclasses.replace(typed_agent_config(args), **kw))


def critic_loss_on(agent, batch):
    with torch.no_grad():  # no augmentation: the views are the batch's frames
        z = agent.critic_target.encoder(batch.next_obs)
        target = agent.td_target(batch.reward, batch.discount, batch.next_obs, z)
        loss, _ = agent.critic_loss([agent.critic.encoder.trunk(batch.obs)], batch.action, target)
    return float(loss)


def test_update_on_a_fixed_batch_lowers_the_critic_loss(fixed_batch):
    agent = make_agent()
    replay = FixedBatchReplay(fixed_batch())
    before = critic_loss_on(agent, replay.batch)
    for _ in range(30):
        agent.update(replay, env_step=0)
    assert critic_loss_on(agent, replay.batch) < 0.5 * before


def test_actor_step_leaves_the_conv_untouched_and_trains_the_actor(fixed_batch):
    agent = make_agent(critic_lr=0.0)  # critic step moves nothing, so any conv change would be the actor's
    conv_before = copy.deepcopy(agent.critic.encoder.trunk.state_dict())
    actor_before = copy.deepcopy(agent.actor.state_dict())
    metrics = agent.update(FixedBatchReplay(fixed_batch()), env_step=0)
    assert "actor_loss" in metrics, "the first update trains the actor"
    for k, v in agent.critic.encoder.trunk.state_dict().items():
        assert torch.equal(v, conv_before[k]), k
    assert any(not torch.equal(v, actor_before[k]) for k, v in agent.actor.state_dict().items())
    # the actor owns no conv parameter: it reads the critic's conv output (tied weights)
    assert not any(p is q for p in agent.actor.parameters() for q in agent.critic.encoder.trunk.parameters())


def test_actor_and_temperature_every_second_update(fixed_batch):
    agent = make_agent()
    replay = FixedBatchReplay(fixed_batch())
    assert "actor_loss" in agent.update(replay, 0)
    assert "actor_loss" not in agent.update(replay, 0)
    assert "actor_loss" in agent.update(replay, 0)


def test_soft_update_arithmetic():
    net, target = torch.nn.Linear(3, 2), torch.nn.Linear(3, 2)
    with torch.no_grad():
        for p in net.parameters():
            p.fill_(1.0)
        for p in target.parameters():
            p.fill_(3.0)
    soft_update(net, target, 0.05)
    for p in target.parameters():
        assert torch.allclose(p, torch.full_like(p, 0.05 * 1.0 + 0.95 * 3.0))


def test_target_ema_uses_head_and_encoder_taus():
    agent = make_agent(critic_tau=0.01, encoder_tau=0.05)
    with torch.no_grad():
        for p in agent.critic.parameters():
            p.fill_(1.0)
        for p in agent.critic_target.parameters():
            p.fill_(0.0)
    agent.update_target()
    for p in agent.critic_target.Q1.parameters():
        assert torch.allclose(p, torch.full_like(p, 0.01))
    for p in agent.critic_target.encoder.parameters():
        assert torch.allclose(p, torch.full_like(p, 0.05))


def test_log_std_bounds_and_squashed_actions(fixed_batch):
    agent = make_agent()
    conv = agent.critic.encoder.trunk(fixed_batch().obs) * 1e3  # extreme features
    mu, pi, log_pi, log_std = agent.actor(conv.detach())
    assert log_std.min() >= -10 - 1e-5 and log_std.max() <= 2 + 1e-5
    assert pi.abs().max() <= 1 and mu.abs().max() <= 1 and torch.isfinite(log_pi).all()


def test_checkpoint_round_trip_restores_identical_updates(fixed_batch):
    a = make_agent()
    replay = FixedBatchReplay(fixed_batch())
    a.update(replay, 0)
    state = copy.deepcopy(a.state_dict())
    b = make_agent(init_temperature=0.5)
    b.load_state_dict(state)
    torch.manual_seed(7)
    ma = a.update(replay, 0)
    torch.manual_seed(7)
    mb = b.update(replay, 0)
    assert float(ma["critic_loss"]) == float(mb["critic_loss"])
    with pytest.raises(ValueError, match="agent"):
        make_agent(name="other").load_state_dict(state)


def test_act_centre_crops_and_is_deterministic_in_eval():
    agent = make_agent()
    obs = np.random.default_rng(0).integers(0, 256, OBS, dtype=np.uint8)
    a1, a2 = agent.act(obs, eval_mode=True), agent.act(obs, eval_mode=True)
    assert a1.shape == (1,) and np.array_equal(a1, a2)

"""Baselines on the SAC core: DrQ's K/M averaging by hand, CURL's loss, and every agent end to end."""

import functools
import json

import pytest
import torch
import torch.nn.functional as F

from ccfdm.harness.hydra_config import compose
from ccfdm.harness.replay import FixedBatchReplay
from ccfdm.harness.validation import instantiate_agent
from tests.run_checks import assert_finished_run

OBS = (9, 56, 56)


def make(name, *over):
    cfg = compose([f"agent={name}", "task=cartpole_swingup", "agent.render_size=56", "agent.crop_size=56",
                   "agent.hidden_dim=64", *over])
    torch.manual_seed(0)
    return instantiate_agent(cfg, OBS, (1,), "cpu")


@pytest.fixture
def batch(random_batch):
    """batch(): 10 random transitions from seed 0, actions in [0, 1) as these tests have always drawn them."""
    return functools.partial(random_batch, batch_size=10, obs_shape=OBS, action_range=(0.0, 1.0))


def test_drq_target_is_the_mean_over_K_and_the_loss_the_sum_over_M(batch):
    agent = make("drq")
    assert agent.num_target_augs == 2 and agent.num_q_augs == 2
    b = batch()
    torch.manual_seed(1)  # the update's random draws, in its order: M shifts of obs, K of next_obs, the policy's noise
    obs = [agent.augment(b.obs) for _ in range(2)]
    next_obs = [agent.augment(b.next_obs) for _ in range(2)]
    assert not torch.equal(obs[0], obs[1]), "two different shifts"
    with torch.no_grad():
        targets = [agent.td_target(b.reward, b.discount, v, agent.critic_target.encoder(v)) for v in next_obs]
        target = (targets[0] + targets[1]) / 2
        expected = 0.0
        for view in obs:
            q1, q2 = agent.critic(view, b.action)
            expected += F.mse_loss(q1, target) + F.mse_loss(q2, target)
    torch.manual_seed(1)
    metrics = agent.update(FixedBatchReplay(b), env_step=0)
    assert float(metrics["critic_loss"]) == pytest.approx(float(expected), rel=1e-5)


def test_drq_k1_m1_is_allowed_and_drq_uses_tanh():
    agent = make("drq", "agent.num_target_augs=1", "agent.num_q_augs=1")
    assert agent.num_target_augs == 1 and agent.critic.encoder.head.tanh


def test_curl_loss_uses_an_independent_crop_and_trains_W(batch):
    agent = make("curl", "agent.render_size=64")
    b = batch(obs_shape=(9, 64, 64))
    W = agent.W.detach().clone()

    metrics = agent.update(FixedBatchReplay(b), 0)
    assert "curl_infonce" in metrics and not torch.equal(W, agent.W)
    assert len(agent.aux_opts) == 2, "faithful double encoder step"
    assert len(make("curl", "agent.render_size=64", "agent.double_encoder_step=false").aux_opts) == 1


def test_cheetah_learning_rate_exception():
    assert compose(["agent=curl", "task=cheetah_run"]).agent.critic_lr == pytest.approx(2e-4)
    assert compose(["agent=curl", "task=walker_walk"]).agent.critic_lr == pytest.approx(1e-3)


@pytest.mark.integration
@pytest.mark.parametrize("agent", ["rad", "curl", "drq", "ccfdm", "ccfdm_code"])
def test_each_agent_trains_end_to_end_on_real_dm_control(pinned_run, agent):
    # the run the determinism check compares (tests/ccfdm/test_determinism.py), trained once for both tests
    run_dir = pinned_run(agent).dir
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["agent"] == agent
    header = (run_dir / "train.csv").read_text().splitlines()[0]
    own_loss = {"curl": "curl_infonce", "ccfdm": "intrinsic_reward", "ccfdm_code": "curl_infonce"}
    extra = own_loss.get(agent, "critic_loss")
    assert extra in header
    # evaluated at the start and every 960 env steps; its own loss logged and finite as the SAC losses
    assert_finished_run(run_dir, 1920, [0, 960, 1920], losses=("critic_loss", "actor_loss", extra))

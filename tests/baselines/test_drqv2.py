"""DrQ-v2 against the official code (facebookresearch/drqv2, vendored in tests/vendor/drqv2): the same weights,
batch and random draws give the same parameters after several updates, and the replay folds n steps as the
official replay does, never across an episode's end."""

import numpy as np
import pytest
import torch

from ccfdm.harness.hydra_config import compose
from ccfdm.harness.replay import Batch, FixedBatchReplay, FrameReplay, ReplaySample
from ccfdm.harness.validation import instantiate_agent
from tests.vendor.drqv2 import drqv2 as official_drqv2
from tests.vendor.drqv2 import replay_buffer as official_replay

OBS = (9, 84, 84)  # the official Encoder's repr_dim is fixed at 32 x 35 x 35: 84x84 frames
HIDDEN, BATCH = 64, 16


def agents():
    torch.manual_seed(0)
    cfg = compose(["agent=drqv2", "task=cartpole_swingup", f"agent.batch_size={BATCH}", f"agent.hidden_dim={HIDDEN}"])
    ours = instantiate_agent(cfg, OBS, (1,), "cpu")
    a = cfg.agent
    official = official_drqv2.DrQV2Agent(
        OBS, (1,), "cpu", lr=a.lr, feature_dim=a.feature_dim, hidden_dim=HIDDEN, critic_target_tau=a.critic_target_tau,
        num_expl_steps=a.num_expl_steps, update_every_steps=a.update_every_steps, stddev_schedule=a.stddev_schedule,
        stddev_clip=a.stddev_clip, use_tb=True)
    official.encoder.convnet.load_state_dict(ours.encoder.convs.state_dict())
    for name in ("actor", "critic", "critic_target"):
        getattr(official, name).load_state_dict(getattr(ours, name).state_dict())
    return ours, official


def parameters(agent, encoder) -> dict[str, torch.Tensor]:
    out = {f"encoder.{k}": v for k, v in encoder.state_dict().items()}
    for name in ("actor", "critic", "critic_target"):
        out.update({f"{name}.{k}": v for k, v in getattr(agent, name).state_dict().items()})
    return out


def test_three_updates_equal_the_official_updates():
    ours, official = agents()
    g = torch.Generator().manual_seed(1)
    batch = Batch(obs=torch.randint(0, 256, (BATCH, *OBS), dtype=torch.uint8, generator=g),
                  action=torch.rand(BATCH, 1, generator=g) * 2 - 1,
                  reward=torch.rand(BATCH, 1, generator=g) * 3, discount=torch.full((BATCH, 1), 0.99 ** 3),
                  next_obs=torch.randint(0, 256, (BATCH, *OBS), dtype=torch.uint8, generator=g))
    replay = FixedBatchReplay(batch)
    before = {k: v.clone() for k, v in parameters(ours, ours.encoder.convs).items()}
    official_iter = iter(lambda: tuple(t.numpy() for t in batch), None)
    for i in range(3):
        step = 2000 + 2 * i + 30_000 * i  # even agent steps (both update); the stddev schedule moves
        torch.manual_seed(100 + i)  # the same shifts and the same policy noise on both sides
        ours_metrics = ours.update(replay, step * ours.action_repeat)
        torch.manual_seed(100 + i)
        official_metrics = official.update(official_iter, step)
        assert ours_metrics.keys() == official_metrics.keys()
        for k, v in official_metrics.items():
            assert float(ours_metrics[k]) == pytest.approx(v, rel=1e-5, abs=1e-6), k
    assert ours.num_updates == 3
    mine, theirs = parameters(ours, ours.encoder.convs), parameters(official, official.encoder.convnet)
    assert mine.keys() == theirs.keys()
    for name, value in theirs.items():
        torch.testing.assert_close(mine[name], value, rtol=0, atol=1e-6, msg=name)
    assert not torch.equal(mine["encoder.0.weight"], before["encoder.0.weight"]), "the updates moved the encoder"
    assert not torch.equal(mine["actor.policy.4.weight"], before["actor.policy.4.weight"]), "and the actor"


def test_an_odd_agent_step_makes_no_update_as_the_official_update_every_steps():
    ours, _ = agents()
    assert ours.update(None, 2001 * ours.action_repeat) == {} and ours.num_updates == 0


def test_acting_explores_uniformly_then_by_the_schedule_and_evaluates_the_mean():
    ours, official = agents()
    obs = np.random.default_rng(0).integers(0, 256, OBS, dtype=np.uint8)
    for step, eval_mode in [(10, False), (5000, False), (5000, True)]:
        torch.manual_seed(3)
        a = ours.act(obs, eval_mode, env_step=step * ours.action_repeat)
        torch.manual_seed(3)
        with torch.no_grad():
            b = official.act(obs, step, eval_mode)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)


EPISODES = (9, 6)  # transitions per episode: the second is still running when sampled (no end yet)


def filled_replay(frame_stack=3):
    rng = np.random.default_rng(5)
    replay = FrameReplay(200, (3, 4, 4), np.uint8, (1,), frame_stack)
    episodes = []
    for length in EPISODES:
        frames = [rng.integers(0, 256, (3, 4, 4), dtype=np.uint8)]
        replay.add_first(frames[0])
        steps = []
        for _ in range(length):
            step = (rng.uniform(-1, 1, 1).astype(np.float32), float(rng.uniform(0, 2)),
                    float(rng.choice([1.0, 0.5])))  # discounts below 1 show how the fold multiplies them
            frames.append(rng.integers(0, 256, (3, 4, 4), dtype=np.uint8))
            replay.add(*step, frames[-1])
            steps.append(step)
        episodes.append((frames, steps))
    return replay, episodes


def official_episode(frames, steps, frame_stack=3):
    """The episode as the official storage holds it: stacked observations, a dummy first transition."""
    stacks = [np.concatenate([frames[max(t - back, 0)] for back in range(frame_stack - 1, -1, -1)])
              for t in range(len(frames))]
    return {"observation": np.stack(stacks),
            "action": np.stack([np.zeros(1, np.float32)] + [s[0] for s in steps]),
            "reward": np.array([[0.0]] + [[s[1]] for s in steps], np.float32),
            "discount": np.array([[1.0]] + [[s[2]] for s in steps], np.float32)}


@pytest.mark.parametrize("nstep", [1, 3])
def test_nstep_batches_equal_the_official_replay_and_never_cross_an_episode_end(nstep, monkeypatch):
    replay, episodes = filled_replay()
    kind = ReplaySample(nstep=nstep, discount=0.99)
    buffer = official_replay.ReplayBuffer(None, 1000, 1, nstep, 0.99, fetch_every=1000, save_snapshot=True)
    start_slot = 0
    for frames, steps in episodes:
        episode = official_episode(frames, steps)
        for idx in range(1, len(steps) + 1):  # 1-based, as the official sampler's `idx`
            a = np.array([start_slot + idx])
            drawable = idx <= len(steps) - nstep + 1
            assert replay._valid_window(a, nstep)[0] == drawable, (start_slot, idx)
            if not drawable:
                continue
            monkeypatch.setattr(replay, "sample_starts", lambda batch_size, n, a=a: a)
            ours = replay.sample(1, kind=kind)
            monkeypatch.setattr(buffer, "_sample_episode", lambda episode=episode: episode)
            monkeypatch.setattr(buffer, "_try_fetch", lambda: None)
            monkeypatch.setattr(np.random, "randint", lambda low, high, idx=idx: idx - 1)
            obs, action, reward, discount, next_obs = buffer._sample()
            np.testing.assert_array_equal(ours.obs[0].numpy(), obs)
            np.testing.assert_array_equal(ours.next_obs[0].numpy(), next_obs)
            np.testing.assert_array_equal(ours.action[0].numpy(), action)
            np.testing.assert_allclose(ours.reward[0].numpy(), reward, rtol=1e-6)
            np.testing.assert_allclose(ours.discount[0].numpy(), discount, rtol=1e-6)
        start_slot += len(steps) + 1


def test_nstep_draws_land_only_on_whole_windows_and_one_step_batches_are_as_before():
    replay, _ = filled_replay()
    starts = replay.sample_starts(2000, 3)
    assert replay._valid_window(starts, 3).all()
    assert set(starts) == {a for a in range(replay.total) if replay._valid_window(np.array([a]), 3)[0]}
    one = filled_replay()[0].sample(4, kind=ReplaySample())  # the 1-step kind takes the path it always took
    plain = filled_replay()[0].sample(4)
    for x, y in zip(one, plain):
        assert torch.equal(x, y)

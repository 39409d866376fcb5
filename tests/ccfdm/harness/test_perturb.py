"""Visual perturbations: they change the pixels, never the physics, more at a harder level; draws repeat."""

import numpy as np

from ccfdm.harness.envs import DMCEnv
from ccfdm.harness.perturb import SETTINGS, Perturber, episode_rng

LEVELS = [("color_easy", "color_medium", "color_hard"), ("camera_easy", "camera_hard")]


def env(seed=0):
    e = DMCEnv("cartpole_swingup", action_repeat=8, seed=seed, image_size=64, shadow_size=1024)
    e.render()
    return e


def frame_under(e, perturber, setting, episode=0):
    perturber.apply(SETTINGS[setting], episode_rng(setting, episode))
    e._env.task.random.seed(0)  # the same initial state for every setting
    return e.reset()[-3:].astype(np.float64)


def test_each_perturbation_changes_the_pixels_more_at_a_harder_level():
    e = env()
    p = Perturber(e.physics)
    clean = frame_under(e, p, "clean")
    diff = {}
    for name in SETTINGS:
        # mean over three episodes' draws, so one lucky small draw does not decide the order
        diff[name] = np.mean([np.abs(frame_under(e, p, name, ep) - clean).mean() for ep in range(3)])
    assert diff["clean"] == 0
    for name in set(SETTINGS) - {"clean"}:
        assert diff[name] > 2.0, f"{name}: mean absolute pixel difference {diff[name]:.2f} (0-255)"
    for levels in LEVELS:
        values = [diff[n] for n in levels]
        assert values == sorted(values), dict(zip(levels, values))
    assert np.array_equal(frame_under(e, p, "clean"), clean), "clean restores the original model exactly"


def test_no_perturbation_changes_the_physics():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (30, 1)).astype(np.float32)
    trajectories = {}
    for name in ("clean", "color_hard", "camera_hard", "light"):
        e = env(seed=3)
        Perturber(e.physics).apply(SETTINGS[name], episode_rng(name, 0))
        e.reset()
        states, rewards = [], []
        for a in actions:
            _, r, _, _ = e.step(a)
            states.append(e.physics.get_state().copy())
            rewards.append(r)
        trajectories[name] = (np.array(states), np.array(rewards))
    for name, (states, rewards) in trajectories.items():
        assert np.array_equal(states, trajectories["clean"][0]), name
        assert np.array_equal(rewards, trajectories["clean"][1]), name


def test_draws_repeat_with_the_seed_and_differ_between_episodes():
    a, b = episode_rng("color_hard", 4).uniform(size=5), episode_rng("color_hard", 4).uniform(size=5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, episode_rng("color_hard", 5).uniform(size=5))
    assert not np.array_equal(a, episode_rng("color_easy", 4).uniform(size=5))

"""Visual perturbations: they change the pixels, never the physics; draws repeat; `clean` is the standard
evaluation; the tool refuses bad input with one line."""

import csv
import json

import numpy as np
import pytest

from ccfdm.harness.envs import DMCEnv
from ccfdm.generalize import SETTINGS, Perturber, episode_rng, main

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


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, request):
    """A tiny real run whose only evaluation is of its final agent on the fresh evaluation env, trained with
    channels-last conv passes (not the plain pass a fresh agent builds: the evaluation must compute as the run
    did to repeat its returns to the digit)."""
    from tests.tiny_configs import make_tiny_cfg

    from ccfdm.train import run

    run_dir = tmp_path_factory.mktemp("gen") / "run"
    run(make_tiny_cfg(run_dir, "train.eval_at_start=false", "train.eval_episodes=2", "train.warmup_agent_steps=100",
                      "compute.channels_last=true", "compute.conv_chunk=0", agent="rad"))
    return run_dir


@pytest.mark.integration
def test_clean_returns_what_the_standard_evaluation_returned(finished_run):
    assert main([str(finished_run), "--settings", "clean,color_hard"]) == 0
    rows = list(csv.DictReader(open(finished_run / "generalization.csv")))
    [standard] = list(csv.DictReader(open(finished_run / "eval.csv")))
    assert [r["setting"] for r in rows] == ["clean", "color_hard"]
    assert rows[0]["episode_returns"] == standard["episode_returns"]
    assert rows[0]["checkpoint_env_step"] == "1000" and rows[0]["suite_version"] == "1"
    assert rows[1]["episode_returns"] != rows[0]["episode_returns"], "color_hard changes what the agent does"
    first = (finished_run / "generalization.csv").read_text()
    assert main([str(finished_run), "--settings", "clean,color_hard"]) == 0
    assert (finished_run / "generalization.csv").read_text() == first, "two calls write identical numbers"
    meta = json.loads((finished_run / "generalization.json").read_text())
    assert meta["suite_version"] == 1 and meta["settings"]["color_hard"]["color"] == 0.3 and meta["commit"]


@pytest.mark.integration
def test_bad_input_is_one_line(finished_run, tmp_path, capsys):
    assert main([str(finished_run), "--settings", "colour_hard"]) == 2
    assert "unknown setting 'colour_hard'" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "config.yaml").write_text((finished_run / "config.yaml").read_text())
    assert main([str(empty)]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    other = tmp_path / "other"
    other.mkdir()
    (other / "config.yaml").write_text((finished_run / "config.yaml").read_text().replace(
        "discount: 0.99", "discount: 0.98"))
    assert main([str(other), "--checkpoint", str(finished_run / "checkpoints" / "latest.pt")]) == 2
    err = capsys.readouterr().err
    assert "another config" in err and len(err.strip().splitlines()) == 1

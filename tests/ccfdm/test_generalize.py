"""The generalization evaluation: `clean` is the standard evaluation; the tool refuses bad input with one line
(the perturbations themselves: tests/ccfdm/harness/test_perturb.py)."""

import csv
import json

import pytest

from ccfdm.generalize import main
from ccfdm.harness.agent_registry import agent_names
from tests.run_checks import copy_for_evaluation


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, request):
    """A tiny real run whose only evaluation is of its final agent on the fresh evaluation env, trained with
    channels-last conv passes (not the plain pass a fresh agent builds: the evaluation must compute as the run
    did to repeat its returns to the digit)."""
    from ccfdm.harness.loop import run
    from tests.tiny_configs import make_tiny_cfg

    run_dir = tmp_path_factory.mktemp("gen") / "run"
    run(make_tiny_cfg(run_dir, "train.eval_at_start=false", "train.eval_episodes=2", "train.warmup_agent_steps=100",
                      "compute.channels_last=true", "compute.conv_chunk=0", agent="rad"))
    return run_dir


@pytest.mark.integration
def test_clean_returns_what_the_standard_evaluation_returned(finished_run):
    assert main([str(finished_run), "--settings", "clean,color_hard"]) == 0
    rows = list(csv.DictReader((finished_run / "generalization.csv").read_text().splitlines()))
    [standard] = list(csv.DictReader((finished_run / "eval.csv").read_text().splitlines()))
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


@pytest.mark.integration
@pytest.mark.parametrize("agent", agent_names())
def test_every_agent_of_the_registry_is_evaluated_or_refused_in_one_line(agent, pinned_run, tmp_path, capsys):
    """Each agent's pinned run (tests/conftest.py), copied: a pixel agent's checkpoint plays clean and color_hard;
    an agent that sees states has nothing to perturb: one line, exit 2, nothing written."""
    from ccfdm.harness.hydra_config import compose

    run_dir = copy_for_evaluation(pinned_run(agent).dir, tmp_path / agent)
    rc = main([str(run_dir), "--settings", "color_hard", "--episodes", "1", "--device", "cpu"])
    err = capsys.readouterr().err
    if compose([f"agent={agent}"]).agent.obs_type == "pixels":
        assert rc == 0, err
        rows = list(csv.DictReader((run_dir / "generalization.csv").read_text().splitlines()))
        assert [(r["setting"], r["episodes"], r["checkpoint_env_step"]) for r in rows] == [
            ("clean", "1", "1920"), ("color_hard", "1", "1920")]
        assert all(float(r["mean_return"]) >= 0 for r in rows)
    else:
        assert rc == 2 and "sees states, not pixels" in err and len(err.strip().splitlines()) == 1
        assert not (run_dir / "generalization.csv").exists()

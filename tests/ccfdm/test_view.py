"""ccfdm.view: Rerun recordings of evaluation rollouts (a real tiny CCFDM run, then short recordings)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from tests.tiny_configs import make_tiny_cfg

ROOT = Path(__file__).resolve().parents[2]
RERUN_CLI = Path(sys.executable).with_name("rerun")


def entity_paths(rrd: Path) -> set[str]:
    """The entity paths of a recording, read back by the rerun CLI of the SDK's version."""
    out = subprocess.run([str(RERUN_CLI), "rrd", "print", str(rrd)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    return {line.split(" - ")[1].strip() for line in out.stdout.splitlines() if line.startswith("Chunk(")}


def verify(rrd: Path) -> None:
    out = subprocess.run([str(RERUN_CLI), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]


def text_data(rrd: Path) -> str:
    out = subprocess.run([str(RERUN_CLI), "rrd", "print", "-vvv", str(rrd)], capture_output=True, text=True, timeout=60)
    return out.stdout


@pytest.fixture(scope="module")
def ccfdm_run(tmp_path_factory):
    """A tiny real CCFDM run (1000 env steps) with train.rerun_eval on, so the training hook runs too."""
    from ccfdm.harness.loop import run

    run_dir = tmp_path_factory.mktemp("view") / "ccfdm-run"
    cfg = make_tiny_cfg(run_dir, "agent.batch_size=8", "train.eval_at_start=false", "train.rerun_eval=true",
                        agent="ccfdm", env_steps=1000)
    mp = pytest.MonkeyPatch()
    mp.delenv("RERUN", raising=False)  # conftest turns Rerun off for every other test
    try:
        run(cfg)
    finally:
        mp.undo()
    return run_dir


def view_main(*argv):
    from ccfdm.view import main

    return main([str(a) for a in argv])


def test_recording_is_written_reopens_and_has_the_entities(ccfdm_run, monkeypatch, capsys):
    monkeypatch.delenv("RERUN", raising=False)
    assert view_main(ccfdm_run, "--max-steps", 6, "--episodes", 2, "--device", "cpu") == 0
    rrd = ccfdm_run / "rerun" / "eval-1000.rrd"
    assert capsys.readouterr().out.strip() == str(rrd)
    verify(rrd)
    paths = entity_paths(rrd)
    expected = {"/frames/render", "/frames/crop", "/policy/action/0", "/policy/entropy", "/critic/q1", "/critic/q2",
                "/reward/extrinsic", "/reward/return", "/ccfdm/fdm_error", "/ccfdm/intrinsic_reward",
                "/ccfdm/positive_similarity", "/episodes", "/run", "/__properties/checkpoint"}
    assert expected <= {p.split(" ")[0] for p in paths}, sorted(paths)
    data = text_data(rrd)
    assert "index_name: env_step" in data and "index_name: episode" in data
    assert "episode 1: return" in data and "stopped after 6 agent steps" in data
    assert not list((ccfdm_run / "rerun").glob("*.part"))

    # A second recording of the same checkpoint never overwrites the first.
    before = rrd.stat().st_mtime_ns
    assert view_main(ccfdm_run, "--max-steps", 2, "--device", "cpu") == 0
    assert rrd.stat().st_mtime_ns == before
    verify(ccfdm_run / "rerun" / "eval-1000-1.rrd")

    # A perturbed episode (ccfdm.generalize's settings) is recorded under its own name.
    assert view_main(ccfdm_run, "--max-steps", 2, "--device", "cpu", "--setting", "color_hard") == 0
    verify(ccfdm_run / "rerun" / "eval-1000-color_hard.rrd")


def test_unknown_setting_is_refused(ccfdm_run, capsys):
    with pytest.raises(SystemExit) as exit_info:
        view_main(ccfdm_run, "--setting", "colour_hard")
    assert exit_info.value.code == 2 and "colour_hard" in capsys.readouterr().err


def test_training_hook_records_the_evaluated_episode(ccfdm_run):
    rrd = ccfdm_run / "rerun" / "train-eval-1000.rrd"
    verify(rrd)
    assert {"/frames/render", "/ccfdm/fdm_error", "/ccfdm/intrinsic_reward"} <= {
        p.split(" ")[0] for p in entity_paths(rrd)}
    evaluated = (ccfdm_run / "eval.csv").read_text().splitlines()[1].split(",")[2]  # mean_return, 1 episode
    assert f"return {float(evaluated):.2f} (ended)" in text_data(rrd), "the replay is the evaluated episode"


def test_rerun_off_writes_nothing(ccfdm_run, monkeypatch, capsys):
    monkeypatch.setenv("RERUN", "off")
    assert view_main(ccfdm_run, "--name", "off-test", "--max-steps", 2) == 0
    assert "RERUN=off" in capsys.readouterr().err
    assert not (ccfdm_run / "rerun" / "off-test.rrd").exists()


def test_run_without_checkpoint_is_refused(ccfdm_run, tmp_path, capsys):
    shutil.copy(ccfdm_run / "config.yaml", tmp_path / "config.yaml")
    assert view_main(tmp_path) == 2
    err = capsys.readouterr().err
    assert "no checkpoint" in err and "Traceback" not in err
    assert view_main(tmp_path / "missing") == 2
    assert "does not exist" in capsys.readouterr().err


def test_checkpoint_of_another_agent_or_config_is_refused(ccfdm_run, tmp_path, capsys):
    other = tmp_path / "sac"
    other.mkdir()
    sac = make_tiny_cfg(other, agent="sac_pixel")
    (other / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.to_container(sac, resolve=True)))
    ckpt = ccfdm_run / "checkpoints" / "latest.pt"
    assert view_main(other, "--checkpoint", ckpt) == 2
    err = capsys.readouterr().err
    assert "of agent 'ccfdm'" in err and "'sac_pixel'" in err

    task = tmp_path / "walker"
    task.mkdir()
    cfg = OmegaConf.load(ccfdm_run / "config.yaml")
    cfg.task = "walker_walk"
    (task / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    assert view_main(task, "--checkpoint", ckpt) == 2
    assert "another config" in capsys.readouterr().err
    assert not (task / "rerun").exists() and not (other / "rerun").exists()


def test_missing_rerun_sdk_says_how_to_install(ccfdm_run, monkeypatch, capsys):
    monkeypatch.delenv("RERUN", raising=False)
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun -> ImportError
    assert view_main(ccfdm_run, "--name", "no-sdk") == 2
    err = capsys.readouterr().err
    assert "rerun-sdk" in err and "make install" in err and "pip install" in err
    assert not (ccfdm_run / "rerun" / "no-sdk.rrd").exists()


def test_spawn_without_display_is_refused(ccfdm_run, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert view_main(ccfdm_run, "--spawn") == 2
    assert "needs a display" in capsys.readouterr().err


def test_serve_binds_localhost():
    from ccfdm.view import serve_command

    cmd = serve_command(Path("x.rrd"), 9090, 9876)
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1" and "--serve-web" in cmd


def test_command_line_bad_input_exits_2_without_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "ccfdm.view", str(tmp_path)], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 2
    assert "config.yaml is missing" in proc.stderr and "Traceback" not in proc.stderr

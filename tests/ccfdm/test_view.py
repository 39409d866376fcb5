"""ccfdm.view: Rerun recordings of evaluation rollouts (a real tiny CCFDM run, then short recordings)."""

import contextlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from ccfdm.harness.agent_registry import agent_names
from tests.run_checks import copy_for_evaluation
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


@pytest.mark.integration
@pytest.mark.parametrize("agent", agent_names())
def test_every_agent_of_the_registry_is_recorded(agent, pinned_run, tmp_path, monkeypatch, capsys):
    """Each agent's pinned run (tests/conftest.py), copied: a recording of its checkpoint that reopens, with the
    frames, each action dimension, Q1/Q2 of the action, the rewards and the run's facts naming the agent."""
    run_dir = copy_for_evaluation(pinned_run(agent).dir, tmp_path / agent)
    monkeypatch.delenv("RERUN", raising=False)
    assert view_main(run_dir, "--max-steps", 3, "--device", "cpu") == 0
    rrd = run_dir / "rerun" / "eval-1920.rrd"
    assert capsys.readouterr().out.strip() == str(rrd)
    verify(rrd)
    paths = {p.split(" ")[0] for p in entity_paths(rrd)}
    assert {"/frames/render", "/policy/action/0", "/critic/q1", "/critic/q2", "/reward/extrinsic", "/reward/return",
            "/episodes", "/run"} <= paths, sorted(paths)
    data = text_data(rrd)
    assert f"# {agent} on cartpole_swingup" in data and "stopped after 3 agent steps" in data


def finished_copy(run_dir: Path, dest: Path) -> Path:
    """A finished run's records and final networks, copied as the campaign's slot leaves them."""
    from ccfdm.harness.checkpoints import save_final_agent

    copy = copy_for_evaluation(run_dir, dest)
    shutil.copy(run_dir / "eval.csv", copy / "eval.csv")
    save_final_agent(copy)
    return copy


def test_the_final_recording_replays_the_last_evaluations_first_episode_small_and_with_its_provenance(
        ccfdm_run, tmp_path, monkeypatch, capsys):
    from ccfdm.harness.provenance import git_state
    from ccfdm.harness.recordings import FINAL_PROPERTY, REPLAYED_EPISODE, final_recording_problems, read_properties
    from ccfdm.harness.run_record import FINAL_RECORDING, FINAL_RECORDING_MAX_BYTES

    run_dir = finished_copy(ccfdm_run, tmp_path / "run")
    monkeypatch.delenv("RERUN", raising=False)
    assert view_main(run_dir, "--final") == 0
    rrd = run_dir / FINAL_RECORDING
    assert capsys.readouterr().out.strip() == str(rrd)
    verify(rrd)
    assert rrd.stat().st_size <= FINAL_RECORDING_MAX_BYTES
    assert str(tmp_path).encode() not in rrd.read_bytes() and str(ROOT).encode() not in rrd.read_bytes(), \
        "a committed record names no path of this machine"
    assert {"/frames/render", "/frames/crop", "/critic/q1", "/critic/q2", "/reward/return", "/ccfdm/fdm_error",
            "/ccfdm/intrinsic_reward"} <= {p.split(" ")[0] for p in entity_paths(rrd)}
    assert "EncodedImage" in text_data(rrd), "frames JPEG-compressed"
    facts = read_properties(rrd)[FINAL_PROPERTY]
    last = (run_dir / "eval.csv").read_text().splitlines()[-1].split(",")
    first_return = float(last[4].split(";")[0])
    assert facts["episode"] == REPLAYED_EPISODE and f"{facts['episode_return']:.4f}" == f"{first_return:.4f}", \
        "the first episode of the last evaluation, played again: its return as eval.csv has it"
    assert facts["checkpoint_env_step"] == facts["last_eval_env_step"] == 1000
    assert facts["recorded_at_commit"] == git_state()["commit"] and facts["trained_under"]
    assert final_recording_problems(run_dir) == []

    before = rrd.read_bytes()
    assert view_main(run_dir, "--final") == 2 and "never overwritten" in capsys.readouterr().err
    assert rrd.read_bytes() == before
    # A return that is not eval.csv's is named by the check that make check-results runs.
    rows = (run_dir / "eval.csv").read_text().splitlines()
    rows[-1] = ",".join([*last[:4], f"{first_return + 1:.4f}", *last[5:]])  # episode_returns: one episode here
    (run_dir / "eval.csv").write_text("\n".join(rows) + "\n")
    [problem] = final_recording_problems(run_dir)
    assert "replays the last evaluation's first episode" in problem


def test_final_networks_saved_without_the_evaluations_rng_play_a_viewing_episode_and_say_so(
        ccfdm_run, tmp_path, monkeypatch, capsys):
    import torch

    from ccfdm.harness.recordings import FINAL_PROPERTY, final_recording_problems, read_properties
    from ccfdm.harness.run_record import FINAL_RECORDING

    run_dir = finished_copy(ccfdm_run, tmp_path / "run")
    saved = torch.load(run_dir / "final_agent.pt", weights_only=False)
    del saved["last_eval_rng"]  # as final_agent.pt of a run that trained before the suite kept it
    torch.save(saved, run_dir / "final_agent.pt")
    monkeypatch.delenv("RERUN", raising=False)
    assert view_main(run_dir, "--final") == 0
    facts = read_properties(run_dir / FINAL_RECORDING)[FINAL_PROPERTY]
    assert facts["episode"].startswith("viewing seed ") and final_recording_problems(run_dir) == []


@pytest.mark.parametrize("extra", [["--checkpoint", "x.pt"], ["--episodes", "2"], ["--setting", "color_hard"]])
def test_final_takes_no_choice_of_episode(ccfdm_run, extra, capsys):
    with pytest.raises(SystemExit) as exit_info:
        view_main(ccfdm_run, "--final", *extra)
    assert exit_info.value.code == 2 and extra[0] in capsys.readouterr().err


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


# ---- the served web viewer ----------------------------------------------------------------------------
def start_serving(run_dir: Path, name: str, log: Path, *extra: str):
    """`python -m ccfdm.view <run> --serve` on two free loopback ports, in a session of its own; (process, ports)."""
    from tests.browser import free_port, wait_for_http

    web, grpc = free_port(), free_port()
    env = {k: v for k, v in os.environ.items() if k != "RERUN"}  # conftest turns Rerun off
    env["PYTHONPATH"] = str(ROOT)
    cmd = [sys.executable, "-m", "ccfdm.view", str(run_dir), "--device", "cpu", "--name", name, *extra, "--serve",
           "--web-port", str(web), "--grpc-port", str(grpc)]
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_for_http(f"http://127.0.0.1:{web}/", proc)
    except BaseException:
        kill_session(proc)
        raise
    return proc, web, grpc


def kill_session(proc) -> None:
    """Whatever a test left running of a server it started: `ccfdm.view` and every process under it. The web
    viewer runs in a process group of its own, which a kill of the view's group alone would leave running (and
    spinning a core) once the view is gone: SIGKILL to each of them, found while the view still runs."""
    import signal

    import psutil

    try:
        members = [psutil.Process(proc.pid), *psutil.Process(proc.pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        members = []
    for member in members:
        with contextlib.suppress(psutil.NoSuchProcess):
            member.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    _, alive = psutil.wait_procs(members, timeout=30)
    assert not alive, f"still running after SIGKILL: {alive}"


@pytest.mark.integration
@pytest.mark.parametrize("signame", ["SIGTERM", "SIGINT"])
def test_serve_stopped_by_a_signal_stops_its_web_viewer_and_frees_the_ports(ccfdm_run, tmp_path, signame):
    import signal

    import psutil

    from tests.browser import port_is_free

    proc, web, grpc = start_serving(ccfdm_run, f"serve-{signame}", tmp_path / "serve.log", "--max-steps", "2")
    try:
        server = psutil.Process(proc.pid).children(recursive=True)
        assert server, "the web viewer runs as a child process"
        os.kill(proc.pid, getattr(signal, signame))  # the parent alone, as `kill` or a process manager sends it
        assert proc.wait(timeout=30) == 0
        _, alive = psutil.wait_procs(server, timeout=15)
        assert not alive, f"still running after {signame} of ccfdm.view: {alive}"
        assert port_is_free(web) and port_is_free(grpc)
    finally:
        kill_session(proc)


def frame_in_screenshot(shot, frames) -> float:
    """How far the screenshot's picture of a frame is from the nearest recorded frame: the mean absolute difference
    (0-255) between a recorded frame and the screenshot's block whose pixels have that frame's colours, sampled
    at the frame's resolution. inf where no block of at least the frame's size has them."""
    import numpy as np

    best = float("inf")
    h, w = frames[0].shape[:2]
    for frame in frames:
        colours = frame.reshape(-1, 3) @ np.array([1 << 16, 1 << 8, 1])
        pixels = shot.astype(np.int64) @ np.array([1 << 16, 1 << 8, 1])
        ys, xs = np.nonzero(np.isin(pixels, colours))
        if len(ys) < h * w:
            continue
        # the block: the densest h x w-or-larger square of matching pixels, around their median
        y0, x0 = int(np.median(ys)), int(np.median(xs))
        rows = ys[np.abs(xs - x0) < 2 * w * 8]
        cols = xs[np.abs(ys - y0) < 2 * h * 8]
        top, bottom, left, right = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
        if bottom - top < h or right - left < w:
            continue
        yy = top + ((np.arange(h) + 0.5) * (bottom - top) / h).astype(int)
        xx = left + ((np.arange(w) + 0.5) * (right - left) / w).astype(int)
        block = shot[np.ix_(yy, xx)]
        best = min(best, float(np.abs(block.astype(float) - frame.astype(float)).mean()))
    return best


def recorded(rrd: Path):
    """The recording read back through rerun's dataframe API, indexed by env_step: its rows as a pandas frame."""
    from rerun.chunk import RrdReader

    store = RrdReader(rrd).stream().collect()
    return store.reader(index="env_step", contents=["/frames/render", "/reward/**", "/ccfdm/fdm_error"]).to_pandas()


@pytest.mark.system
def test_the_web_viewer_in_headless_chromium_shows_the_frames_and_series_of_the_recorded_episode(ccfdm_run, tmp_path):
    import base64
    import io
    import re
    import time

    import numpy as np
    from PIL import Image

    from tests.browser import CHROMIUM, SOFTWARE_GL_FLAGS, chromium_page

    if CHROMIUM is None:
        pytest.skip("no chromium (apt-get install chromium)")
    pytest.importorskip("playwright", reason="the browser extra: pip install -e .[browser]")
    pytest.importorskip("datafusion", reason="rerun's dataframe API: pip install -e .[browser]")
    steps = 20
    proc, web, grpc = start_serving(ccfdm_run, "browser", tmp_path / "serve.log", "--max-steps", str(steps))
    try:
        # The recording the server serves, entity by entity, against the episode it recorded.
        rows = recorded(ccfdm_run / "rerun" / "browser.rrd")
        played = re.search(r"episode 0: return (-?[\d.]+)", (tmp_path / "serve.log").read_text())
        ar = OmegaConf.load(ccfdm_run / "config.yaml").action_repeat
        series = rows.dropna(subset=["/reward/return:Scalars:scalars"])
        assert series["env_step"].tolist() == [ar * i for i in range(steps)], "one row per agent step"
        returns = np.array([v[0] for v in series["/reward/return:Scalars:scalars"]])
        rewards = np.array([v[0] for v in series["/reward/extrinsic:Scalars:scalars"]])
        assert returns == pytest.approx(np.cumsum(rewards), rel=1e-5), "the return is the sum of the rewards so far"
        assert played and round(float(returns[-1]), 2) == float(played.group(1)), "the return the episode printed"
        errors = np.array([v[0] for v in series["/ccfdm/fdm_error:Scalars:scalars"]])
        assert len(errors) == steps and np.isfinite(errors).all() and (errors > 0).all()
        frames = []
        for buffer, fmt in rows.dropna(subset=["/frames/render:Image:buffer"])[
                ["/frames/render:Image:buffer", "/frames/render:Image:format"]].itertuples(index=False):
            frames.append(np.asarray(buffer[0], dtype=np.uint8).reshape(fmt[0]["height"], fmt[0]["width"], 3))
        assert len(frames) == steps + 1, "a frame per agent step and the last observation"

        # The browser: the viewer loads the recording from the server and paints the frame.
        url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
        with chromium_page(tmp_path / "chromium", SOFTWARE_GL_FLAGS) as page:
            cdp = page.context.new_cdp_session(page)  # a screenshot that does not wait for web fonts (none load here)
            page.goto(url)
            deadline, distance = time.time() + 300, float("inf")
            while distance > 2.0:
                assert time.time() < deadline, "the viewer never painted a recorded frame"
                time.sleep(3)
                png = base64.b64decode(cdp.send("Page.captureScreenshot", {"format": "png"})["data"])
                shot = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
                top_left = shot[: shot.shape[0] // 2, : shot.shape[1] // 2]  # the blueprint's rendered-frame view
                distance = frame_in_screenshot(top_left, frames)
            time.sleep(3)  # the series views finish painting
            (tmp_path / "rerun-web-viewer.png").write_bytes(
                base64.b64decode(cdp.send("Page.captureScreenshot", {"format": "png"})["data"]))
            title = page.title()
        assert title == "Rerun Viewer"
        assert frames[-1].std() > 5, "the recorded frame itself is not blank"
        print(f"screenshot: {tmp_path / 'rerun-web-viewer.png'}")
    finally:
        kill_session(proc)

"""TensorBoard events as a view of the CSV records: equal values, no step twice across a resume, HParams that
differ where configs do, and events for committed runs from their CSVs alone."""

import csv
import shutil
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from ccfdm.harness import tensorboard_sink

pytest.importorskip("tensorboard")
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

REPO = Path(__file__).resolve().parents[3]
COMMITTED = REPO / "results/runs/cartpole_swingup/curl/100k/seed1"


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    acc = EventAccumulator(str(run_dir / tensorboard_sink.BOARD_DIR), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def column(path: Path, name: str) -> list[tuple[int, float]]:
    with open(path, newline="") as f:
        return [(int(float(r["env_step"])), float(r[name])) for r in csv.DictReader(f) if r.get(name) not in ("", None)]


def assert_events_equal_the_csvs(run_dir: Path, train_metric: str):
    events = scalars(run_dir)
    for tag, points in events.items():
        steps = [s for s, _ in points]
        assert steps == sorted(set(steps)), f"{tag}: a step written twice or out of order"
    for tag, path, name in (("eval/mean_return", "eval.csv", "mean_return"),
                            (tensorboard_sink.train_tag(train_metric), "train.csv", train_metric)):
        got, want = events[tag], column(run_dir / path, name)
        assert [s for s, _ in got] == [s for s, _ in want], f"{tag}: the steps of {path}"
        assert [v for _, v in got] == pytest.approx([v for _, v in want], rel=1e-6), f"{tag}: the values of {path}"


def test_events_of_a_committed_run_are_made_from_its_csvs(tmp_path):
    run_dir = tmp_path / "seed1"
    shutil.copytree(COMMITTED, run_dir)
    from ccfdm.board import main

    assert main(["events", str(tmp_path)]) == 0
    assert_events_equal_the_csvs(run_dir, "critic_loss")
    assert "contrastive/aux_loss" in scalars(run_dir), "CURL's InfoNCE is grouped as contrastive"
    assert main(["events", str(tmp_path)]) == 0, "again: rebuilt, not appended"
    assert_events_equal_the_csvs(run_dir, "critic_loss")


def test_hparams_of_two_runs_of_a_sweep_differ_only_where_their_configs_do():
    from ccfdm.harness.hydra_config import compose

    base = ["agent=ccfdm", "task=cartpole_swingup", "run_dir=_"]
    a = OmegaConf.to_container(compose(base + ["seed=1"]), resolve=True)
    b = OmegaConf.to_container(compose(base + ["seed=2", "agent.intrinsic_weight=0.5"]), resolve=True)
    ha, hb = tensorboard_sink.hparams_of(a), tensorboard_sink.hparams_of(b)
    assert ha.keys() == hb.keys() and {k for k in ha if ha[k] != hb[k]} == {"seed", "agent.intrinsic_weight"}
    assert all(isinstance(v, (int, float, str, bool)) for v in ha.values())


def test_without_tensorboard_the_run_says_so_once_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(tensorboard_sink, "available", lambda: False)
    notes = []
    b = tensorboard_sink.Board(tmp_path, {}, enabled=True, say=notes.append)
    b.train_row({"env_step": 8, "critic_loss": 1.0})
    b.hparams()
    b.close()
    assert len(notes) == 1 and "tensorboard" in notes[0] and not (tmp_path / tensorboard_sink.BOARD_DIR).exists()


@pytest.mark.integration
def test_a_resumed_run_writes_each_step_once_and_its_events_equal_its_csvs(tmp_path, tiny_cfg):
    from ccfdm.harness.loop import run

    run_dir = tmp_path / "run"

    def killed_after_its_evaluation_at_2000(env_step, _):  # the checkpoint is at 1000: rows 1000-2000 are redone
        if env_step == 2000:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(tiny_cfg(run_dir, agent="sac_state", env_steps=3000), on_eval=killed_after_its_evaluation_at_2000)
    assert max(s for s, _ in scalars(run_dir)["eval/mean_return"]) == 2000, "events past the checkpoint"
    run(tiny_cfg(run_dir, agent="sac_state", env_steps=3000))
    assert_events_equal_the_csvs(run_dir, "critic_loss")
    assert [s for s, _ in scalars(run_dir)["eval/mean_return"]] == [0, 1000, 2000, 3000]


from tests.browser import CHROMIUM, CHROMIUM_FLAGS  # noqa: E402


@pytest.mark.system
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium (apt-get install chromium)")
def test_make_board_serves_a_page_that_headless_chromium_renders_with_the_runs_scalars(tmp_path):
    import os
    import signal
    import socket
    import subprocess
    import time
    import urllib.request

    root = tmp_path / "runs"
    shutil.copytree(COMMITTED, root / "cartpole_swingup" / "curl" / "100k" / "seed1")
    from ccfdm.board import main

    assert main(["events", str(root)]) == 0
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen(["make", "--no-print-directory", "board", f"RUNS={root}", f"PORT={port}"], cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        for line in server.stdout:  # make's own lines first, then the address the target prints
            if f"http://127.0.0.1:{port}/" in line:
                break
        else:
            raise AssertionError("make board printed no address")
        deadline = time.time() + 120
        while True:  # the data API lists the run's scalar tags once its events are loaded
            try:
                tags = urllib.request.urlopen(f"http://127.0.0.1:{port}/data/plugin/scalars/tags", timeout=5)
                if "eval/mean_return" in tags.read().decode():
                    break
            except OSError:
                pass
            assert time.time() < deadline and server.poll() is None, "TensorBoard never served the run's scalars"
            time.sleep(1)
        flags = [CHROMIUM, "--headless", *CHROMIUM_FLAGS,
                 f"--user-data-dir={tmp_path / 'chromium'}", "--window-size=1400,1000"]
        url = f"http://127.0.0.1:{port}/#timeseries"
        shot = tmp_path / "board.png"
        subprocess.run(flags + ["--virtual-time-budget=20000", f"--screenshot={shot}", url], capture_output=True,
                       timeout=180)
        assert shot.is_file() and shot.stat().st_size > 10_000, "a screenshot of the rendered page"
        # The page fills its run list and cards from requests of its own; on a loaded machine a first load can be
        # dumped before they answer (seen once in CI), so two fresh loads, given longer, are tried before it fails.
        for budget_ms in (20_000, 40_000, 60_000):
            dom = subprocess.run(flags + [f"--virtual-time-budget={budget_ms}", "--dump-dom", url], capture_output=True,
                                 text=True, timeout=180).stdout
            if "cartpole_swingup/curl/100k/seed1" in dom and "eval/mean_return" in dom:
                break
        else:
            raise AssertionError(f"three loads of the page never showed the run and its scalars: {dom[-2000:]}")
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)

"""sweeps.operations.gpu_window: the tiny window end to end on a CPU (preflight, bench, runs until the deadline,
archives), its records imported by sweeps.operations.import_records; the archive limits; the refusals before any
compute."""

import json
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from sweeps.operations.gpu_window import ARCHIVE_MAX_BYTES, WindowError, pack, preflight, window_queue
from tests.run_checks import assert_finished_run

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.integration
def test_tiny_window_end_to_end_then_import(tmp_path):
    out, work, runs = tmp_path / "out", tmp_path / "work", tmp_path / "runs"
    proc = subprocess.run([sys.executable, "-m", "sweeps.operations.gpu_window", "--minutes", "3", "--out", str(out),
                           "--tiny", "--work", str(work)], cwd=ROOT, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-2000:]
    files = sorted(out.iterdir())
    assert 2 <= len(files) <= 8 and all(f.stat().st_size <= ARCHIVE_MAX_BYTES for f in files)
    summary = json.loads((out / "window.json").read_text())
    assert summary["wall_s"] <= 3 * 60 + 5, "the window outlasted its deadline"
    assert summary["finished"], f"no run finished: {summary}"
    assert summary["speed_levers"] == {"tf32": False, "compile": False, "cuda_graphs": False}
    levels = summary["bench"]["concurrency"]["levels"]
    assert set(levels) == {"1", "2"} and summary["concurrent_runs"] in (1, 2)
    assert set(summary["bench"]["update_s"]) == {f"{m}@8" for m in ("ccfdm", "curl", "rad", "drq", "sac_pixel",
                                                                      "ccfdm_code")}
    # table order first, but a later (cheaper) cell starts where the next one would not end before the deadline
    assert all(rel.startswith("cartpole_swingup/") and "/1k/seed" in rel for rel in summary["finished"])
    archives = [str(f) for f in files if f.name.startswith("records-")]
    with tarfile.open(archives[0]) as tar:
        for member in tar:  # the records (window.json names the scratch folder, the records must not)
            if member.name == "window.json":
                continue
            assert str(tmp_path) not in tar.extractfile(member).read().decode(), f"{member.name}: absolute path"

    def imported(*extra):
        return subprocess.run([sys.executable, "-m", "sweeps.operations.import_records", *archives,
                               "--runs-root", str(runs), "--table-out", str(tmp_path / "table"), *extra],
                              cwd=ROOT, capture_output=True, text=True)

    refused = imported()  # tiny runs are not the suite's configs
    assert refused.returncode == 2 and "--allow-overrides" in refused.stderr and not runs.exists()
    done = imported("--allow-overrides")
    assert done.returncode == 0, done.stderr[-2000:]
    for rel in summary["finished"]:
        meta = json.loads((runs / rel / "meta.json").read_text())
        assert meta["status"] == "finished" and meta["window"]["device"] == "cpu"
        assert_finished_run(runs / rel, 1000, [1000])  # the tiny window's 1000 steps, no evaluation at the start
        assert meta["window"]["speed_levers"]["tf32"] is False and meta["speed_levers"]["compile"] is False
    assert (tmp_path / "table" / "table.md").exists()
    again = imported("--allow-overrides")
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1
    assert "already holds a run" in again.stderr


def test_pack_splits_into_archives_under_the_limit(tmp_path):
    import os

    runs = [{f"runs/t/m/1k/seed{i}/train.csv": os.urandom(3000)} for i in range(5)]  # incompressible
    paths = pack(runs, {"minutes": 1}, tmp_path / "a", max_bytes=8000, max_files=7)
    assert len(paths) >= 3 and all(p.stat().st_size <= 8000 for p in paths)
    names = set()
    for p in paths:
        with tarfile.open(p) as tar:
            members = tar.getnames()
        assert "window.json" in members
        names |= set(members) - {"window.json"}
    assert names == {next(iter(r)) for r in runs}
    with pytest.raises(WindowError, match="archives"):
        pack(runs, {"minutes": 1}, tmp_path / "b", max_bytes=8000, max_files=2)


def test_a_window_without_a_gpu_is_refused_at_once(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sweeps.operations.gpu_window", "--minutes", "8",
                           "--out", str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--tiny" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("flag", ["--archives", "--archive-mib"])
def test_the_archive_limits_are_checked_before_anything_runs(tmp_path, flag):
    proc = subprocess.run([sys.executable, "-m", "sweeps.operations.gpu_window", "--minutes", "3", "--tiny",
                           "--out", str(tmp_path / "o"), flag, "0"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and proc.stderr.strip() == f"error: {flag}: must be > 0, got 0" + (
        ".0" if flag == "--archive-mib" else "")
    assert not (tmp_path / "o").exists()


def test_a_software_renderer_on_a_gpu_stops_the_preflight(monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    with pytest.raises(WindowError, match="llvmpipe.*setup.sh"):
        preflight("cuda", tiny=False)


def test_the_queue_is_in_table_order(tmp_path):
    queue = window_queue(tmp_path / "runs", tiny=False, results_runs=tmp_path / "none")
    first = [(c.task, c.method, c.seed) for c, _ in queue[:6]]
    assert first == [("cartpole_swingup", "ccfdm", s) for s in range(1, 6)] + [("cartpole_swingup", "curl", 1)]
    assert queue[0][0].budget == 100_000 and all(extra == [] for _, extra in queue)
    assert [c.task for c, _ in queue][30] == "reacher_easy"

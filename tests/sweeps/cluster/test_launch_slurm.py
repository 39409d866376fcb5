"""Sweeps on a real (one-node) Slurm cluster through Hydra's submitit launcher: an array job whose
records land where the local launcher puts them, a re-launch that submits nothing, and a job past its
time limit that is requeued and resumes from its checkpoint."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ccfdm.harness.records import PROJECT_ROOT
from sweeps.grid import expand, load_spec
from sweeps.launch import main

# Real runs of the smallest agent (sac_state, the tiny profile, small nets, checkpoints every 500 env steps).
TINY = {"profile": "tiny", "agent.hidden_dim": 64, "train.checkpoint_every_env_steps": 500, "train.progress": "false"}


def slurm_launch_args(tmp_path: Path, partition: str, seeds: str, budget: int, **launcher) -> list[str]:
    """The command line of `python -m sweeps.launch` under test (the README shows the same)."""
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    launcher = {"partition": partition, "gpus_per_node": 0, "cpus_per_task": 1, "mem_gb": 2, **launcher}
    return ["paper_grid", "--methods", "sac_state", "--tasks", "cartpole_swingup", "--seeds", seeds,
            "--budget", str(budget), "--runs-root", str(tmp_path / "runs"), "--estimate", "none", *sets,
            f"hydra.sweep.dir={tmp_path / 'sweep'}", "hydra/launcher=slurm",
            *(f"hydra.launcher.{k}={v}" for k, v in launcher.items())]


def run_dirs(tmp_path: Path, seeds: list[int], budget: int) -> list[Path]:
    """Where the local launcher would put these runs (the plan's own run dirs)."""
    cells = expand(load_spec("paper_grid", methods=["sac_state"], tasks=["cartpole_swingup"], seeds=seeds,
                             budget=budget, runs_root=str(tmp_path / "runs"),
                             extra_overrides=[f"{k}={v}" for k, v in TINY.items()]))
    return [Path(c.run_dir) for c in cells]


def eval_steps(run_dir: Path) -> list[int]:
    with open(run_dir / "eval.csv") as f:
        return [int(row["env_step"]) for row in csv.DictReader(f)]


def test_a_sweep_runs_as_one_array_job_and_a_relaunch_submits_nothing(slurm, tmp_path, capsys):
    args = slurm_launch_args(tmp_path, slurm.partition, "1,2", 2000, timeout_min=20)
    before = slurm.job_ids()
    assert main(args) == 0
    jobs = slurm.jobs(since=before)
    assert len({j["ArrayJobId"] for j in jobs}) == 1, jobs  # one submission: an array job
    assert sorted(int(j["ArrayTaskId"]) for j in jobs) == [0, 1]
    assert {j["JobState"] for j in jobs} == {"COMPLETED"}
    for run_dir in run_dirs(tmp_path, [1, 2], 2000):
        meta = json.loads((run_dir / "meta.json").read_text())
        assert meta["status"] == "finished" and meta["env_steps"] == 2000
        assert eval_steps(run_dir) == [0, 1000, 2000]
    capsys.readouterr()

    known = slurm.job_ids()
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "nothing to do" in out and "launching" not in out
    assert slurm.job_ids() == known


def test_a_job_past_its_time_limit_is_requeued_and_resumes_from_its_checkpoint(slurm, tmp_path):
    # One-minute limit, USR2 ten seconds before it: submitit checkpoints (the run's own checkpoint is on disk)
    # and requeues the array task; the next start resumes the run. The budget is one no CPU reaches in a
    # minute, so the requeue happens on any machine; once the resumed start has evaluated, the job is cancelled.
    budget = 100_000
    args = slurm_launch_args(tmp_path, slurm.partition, "1", budget, timeout_min=1, signal_delay_s=10)
    (run_dir,) = run_dirs(tmp_path, [1], budget)
    before = slurm.job_ids()
    launch_log = tmp_path / "launch.log"
    with open(launch_log, "w") as log:
        launcher = subprocess.Popen([sys.executable, "-m", "sweeps.launch", *args], cwd=PROJECT_ROOT,
                                    env=dict(os.environ, **slurm.env()), stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)  # its own group: the launcher starts sweeps.job
    try:
        resumed_at = wait_for_resumed_evaluation(slurm, before, run_dir, launch_log, timeout=600)
        (job,) = slurm.jobs(since=before, timeout=0)
        assert int(job["Restarts"]) >= 1, job  # Slurm requeued the same job, not a new submission
    finally:
        for job_id in slurm.job_ids() - before:
            subprocess.run(["scancel", str(job_id)], env=dict(os.environ, **slurm.env()), check=False)
        os.killpg(launcher.pid, signal.SIGKILL)
        launcher.wait()
    evals = eval_steps(run_dir)
    assert resumed_at > 0 and resumed_at % 500 == 0  # from the last checkpoint, not from scratch
    assert evals == list(range(0, evals[-1] + 1, 1000)) and evals[-1] > resumed_at  # each evaluation once


def wait_for_resumed_evaluation(slurm, before: set[int], run_dir: Path, launch_log: Path, timeout: float) -> int:
    """Poll the run's records until a second start of the job has resumed it and evaluated past the
    resume point; returns the env step that start resumed at."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        meta_path = run_dir / "meta.json"
        if meta_path.exists():
            segments = json.loads(meta_path.read_text())["segments"]
            if len(segments) >= 2:
                resumed_at = segments[1]["env_steps"][0]
                evals = eval_steps(run_dir)
                if evals and evals[-1] > resumed_at:
                    return resumed_at
        time.sleep(2)
    meta = (run_dir / "meta.json").read_text() if (run_dir / "meta.json").exists() else None
    raise AssertionError(f"no resumed evaluation within {timeout:.0f} s; jobs: {slurm.jobs(since=before, timeout=0)}; "
                         f"meta: {meta}; launcher: {launch_log.read_text()[-2000:]}")

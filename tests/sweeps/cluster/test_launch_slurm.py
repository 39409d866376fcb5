"""Sweeps on a real (one-node) Slurm cluster through Hydra's submitit launcher: an array job whose
records land where the local launcher puts them, a re-launch that submits nothing, and a job past its
time limit that is requeued and resumes from its checkpoint."""

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

from ccfdm.harness.records import PROJECT_ROOT
from sweeps.grid import expand, load_spec
from sweeps.launch import main

# Real runs of the smallest agent (sac_state, the tiny profile, small nets, checkpoints every 500 env steps).
TINY = {"profile": "tiny", "train.checkpoint_every_env_steps": 500, "train.progress": "false"}


def slurm_launch_args(tmp_path: Path, partition: str, seeds: str, budget: int, **launcher) -> list[str]:
    """The command line of `python -m sweeps.launch` under test (docs/sweeps.md shows the same)."""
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
    # and requeues the array task; the next start resumes the run. Slurm checks limits every 30 s, so USR2
    # comes 20-50 s into a start (past the run's first 500-step checkpoint). The budget is 75 s of this
    # machine's training (measured just before): more than any one-minute start can train, and a few starts
    # finish it. The start that finishes it may still be exiting when its USR2 comes: the job ignores it
    # then, so it ends COMPLETED rather than requeued again.
    budget = max(4000, math.ceil(training_rate(tmp_path / "calibration") * 75 / 1000) * 1000)
    args = slurm_launch_args(tmp_path, slurm.partition, "1", budget, timeout_min=1, signal_delay_s=10,
                             max_num_timeout=30)
    before = slurm.job_ids()
    assert main(args) == 0
    (job,) = slurm.jobs(since=before)
    assert job["JobState"] == "COMPLETED" and int(job["Restarts"]) >= 1, \
        (budget, {k: job.get(k) for k in ("JobState", "Restarts", "ExitCode", "Reason")}, job_log(tmp_path))
    (run_dir,) = run_dirs(tmp_path, [1], budget)
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["failure"] is None
    assert len(meta["segments"]) >= 2  # trained over more than one start of the job
    resumed_at = meta["segments"][1]["env_steps"][0]
    assert resumed_at > 0 and resumed_at % 500 == 0  # from the last checkpoint, not from scratch
    assert eval_steps(run_dir) == list(range(0, budget + 1, 1000))  # each evaluation once, in order


def job_log(tmp_path: Path) -> str:
    """What submitit, srun and slurmstepd said over the job's starts (its stderr log), for a failure message."""
    lines = [line for log in sorted((tmp_path / "sweep" / ".submitit").glob("*/*_log.err"))
             for line in log.read_text().splitlines() if line.startswith(("submitit", "srun", "slurmstepd", "INFO"))]
    return "\n".join(lines[-40:])


def training_rate(run_dir: Path) -> float:
    """Env steps per second of the same tiny run on this machine, with the same environment as the job:
    a 2000-env-step run, timed from its own eval.csv between the evaluations at 1000 and 2000 (past its
    warm-up, one evaluation included, as in the job)."""
    overrides = [f"{k}={v}" for k, v in TINY.items()]
    done = subprocess.run([sys.executable, "-m", "ccfdm.train", "agent=sac_state", "task=cartpole_swingup", "seed=1",
                           "env_steps=2000", f"run_dir={run_dir}", *overrides], cwd=PROJECT_ROOT,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    with open(run_dir / "eval.csv") as f:
        wall = {int(row["env_step"]): float(row["wall_time_s"]) for row in csv.DictReader(f)}
    return 1000 / (wall[2000] - wall[1000])

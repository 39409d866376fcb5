"""Sweeps on a real (one-node) Slurm cluster through Hydra's submitit launcher: an array job whose
records land where the local launcher puts them, a re-launch that submits nothing, and a job past its
time limit that is requeued and resumes from its checkpoint."""

import csv
import json
from pathlib import Path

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
    # and requeues the array task; the next start resumes the run. 8000 env steps take well over a minute
    # on an idle machine (two or three starts); a loaded one needs more starts, hence the generous requeue cap.
    budget = 8000
    args = slurm_launch_args(tmp_path, slurm.partition, "1", budget, timeout_min=1, signal_delay_s=10,
                             max_num_timeout=30)
    before = slurm.job_ids()
    assert main(args) == 0
    (job,) = slurm.jobs(since=before)
    assert job["JobState"] == "COMPLETED" and int(job["Restarts"]) >= 1, job
    (run_dir,) = run_dirs(tmp_path, [1], budget)
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished"
    assert len(meta["segments"]) >= 2  # trained over more than one start of the job
    assert meta["segments"][1]["env_steps"][0] > 0  # the second start resumed, it did not start over
    assert eval_steps(run_dir) == list(range(0, budget + 1, 1000))  # each evaluation once, in order

"""Sweeps on a real (one-node) Slurm cluster through Hydra's submitit launcher: an array job whose
records land where the local launcher puts them, a re-launch that submits nothing, and a job sent its
time-limit signal that is requeued and resumes from its checkpoint (each start stopped after the same
number of checkpoints, not after a number of seconds, so the test takes the same starts on a loaded
machine as on an idle one)."""

import csv
import json
import os
import subprocess
import threading
import time
from pathlib import Path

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


# The requeue test stops each start of its job after the same progress, however fast the machine trains: once the
# run has written PER_START_CHECKPOINTS checkpoints (500 env steps apart) past the one it started from.
PER_START_CHECKPOINTS, CHECKPOINT_EVERY, REQUEUE_BUDGET = 2, TINY["train.checkpoint_every_env_steps"], 2000


class TimeLimitAfterCheckpoints(threading.Thread):
    """Sends the job its time-limit signal (USR2 to its steps, as Slurm's `--signal=USR2@<signal_delay_s>` does) once
    the start that is running has checkpointed PER_START_CHECKPOINTS times, read from the run's meta.json (its last
    segment: the env steps this start began at and last checkpointed at), unless that checkpoint is the run's last.
    Past `deadline_s` it cancels the job, so that the launcher returns and the test fails saying so."""

    def __init__(self, slurm, since: set[int], run_dir: Path, budget: int, deadline_s: float):
        super().__init__(daemon=True)
        self.slurm, self.since, self.meta, self.budget = slurm, since, run_dir / "meta.json", budget
        self.deadline = time.time() + deadline_s
        self.done = threading.Event()
        self.log: list[str] = []  # what it saw and did, for a failure message
        self.signalled: list[list[int]] = []  # the span of each start it stopped
        self.cancelled = False

    def run(self):
        job, stopped = None, set()
        while not self.done.wait(0.1):
            if job is None:
                try:
                    jobs = [line for line in self.slurm.scontrol("show", "job", "--oneliner").splitlines()
                            if "JobId=" in line]
                except subprocess.CalledProcessError as err:
                    self.log.append(f"scontrol: {err.stderr.strip()}")
                    continue
                fields = [dict(w.split("=", 1) for w in line.split() if "=" in w) for line in jobs]
                new = [f for f in fields if int(f["JobId"]) not in self.since]
                if new:  # one array task: <array job>_<task>
                    job = f"{new[0]['ArrayJobId']}_{new[0]['ArrayTaskId']}" if "ArrayJobId" in new[0] \
                        else new[0]["JobId"]
            if time.time() > self.deadline:
                self.cancelled = True
                self.log.append(f"deadline: scancel {job}")
                if job is not None:
                    subprocess.run(["scancel", job], env=dict(os.environ, **self.slurm.env()), capture_output=True)
                return
            try:
                meta = json.loads(self.meta.read_text())
            except (OSError, ValueError):
                continue
            if job is None or meta.get("status") != "running" or not meta.get("segments"):
                continue
            segment = meta["segments"][-1]
            began, checkpointed = segment["env_steps"]
            if segment["start"] in stopped or checkpointed - began < PER_START_CHECKPOINTS * CHECKPOINT_EVERY \
                    or checkpointed >= self.budget:
                continue
            got = subprocess.run(["scancel", "--signal=USR2", job], env=dict(os.environ, **self.slurm.env()),
                                 capture_output=True, text=True)
            stopped.add(segment["start"])
            self.signalled.append([began, checkpointed])
            self.log.append(f"start {len(meta['segments'])} ({segment['start']}) checkpointed at {checkpointed} "
                            f"from {began}: scancel --signal=USR2 {job}: rc {got.returncode} {got.stderr.strip()}")


def test_a_job_at_its_time_limit_is_requeued_and_resumes_from_its_checkpoint(slurm, tmp_path):
    # Slurm's time-limit signal (USR2, `signal_delay_s` before the limit) comes from the test, once the start has
    # trained PER_START_CHECKPOINTS checkpoints: submitit checkpoints (the run's own checkpoint is on disk) and
    # requeues the array task; the next start resumes the run. A 10-minute limit makes submitit count every USR2
    # as a time-out (it calls a signal a time-out past min(0.8 limit, limit - 10 min)), so each start spends
    # one of max_num_timeout as at a real limit, which stays there as a backstop. The first start is stopped
    # from 0 at 1000 or just past it, the second resumes from that checkpoint and finishes the 2000 env steps
    # (its last checkpoint is the run's: no signal). The start that finishes it may still be exiting when a
    # USR2 comes: the job ignores it then, so it ends COMPLETED rather than requeued again.
    budget = REQUEUE_BUDGET
    args = slurm_launch_args(tmp_path, slurm.partition, "1", budget, timeout_min=10, signal_delay_s=10,
                             max_num_timeout=5)
    (run_dir,) = run_dirs(tmp_path, [1], budget)
    before = slurm.job_ids()
    limiter = TimeLimitAfterCheckpoints(slurm, before, run_dir, budget, deadline_s=15 * 60)
    limiter.start()
    try:
        assert main(args) == 0
    finally:
        limiter.done.set()
        limiter.join()
    assert not limiter.cancelled, ("the job did not finish within 15 minutes", limiter.log, job_log(tmp_path))
    assert limiter.signalled, ("no start checkpointed twice before the run's end", limiter.log, job_log(tmp_path))
    (job,) = slurm.jobs(since=before)
    assert job["JobState"] == "COMPLETED" and int(job["Restarts"]) >= 1, \
        ({k: job.get(k) for k in ("JobState", "Restarts", "ExitCode", "Reason")}, limiter.log, job_log(tmp_path))
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["failure"] is None
    assert len(meta["segments"]) >= 2, limiter.log  # trained over more than one start of the job
    resumed_at = meta["segments"][1]["env_steps"][0]
    assert resumed_at > 0 and resumed_at % 500 == 0  # from the last checkpoint, not from scratch
    # each start resumed from the checkpoint its predecessor last wrote (the newest on disk), and each stopped
    # start kept in its record the checkpoints it was stopped after: the same progress per start, whatever the load
    spans = [segment["env_steps"] for segment in meta["segments"]]
    for (_, reached), (began, _) in zip(spans, spans[1:]):
        assert began >= reached and began % CHECKPOINT_EVERY == 0, spans
    for began, checkpointed in limiter.signalled:
        assert any(a == began and b >= checkpointed for a, b in spans), (limiter.signalled, spans)
    assert eval_steps(run_dir) == list(range(0, budget + 1, 1000))  # each evaluation once, in order


def job_log(tmp_path: Path) -> str:
    """What submitit, srun and slurmstepd said over the job's starts (its stderr log), for a failure message."""
    lines = [line for log in sorted((tmp_path / "sweep" / ".submitit").glob("*/*_log.err"))
             for line in log.read_text().splitlines() if line.startswith(("submitit", "srun", "slurmstepd", "INFO"))]
    return "\n".join(lines[-40:])

"""Launching sweeps: real tiny runs (sac_state, 1000 env steps, small nets), re-launch runs nothing,
interrupted runs resume, locked runs are left alone, bad input fails before any run."""

import json
import os
import signal
import socket
from pathlib import Path

import pytest

from ccfdm.harness.agent_registry import agent_names
from sweeps.compose import compose_run
from sweeps.grid import expand, load_spec, make_plan
from sweeps.launch import estimate, main
from sweeps.locks import run_lock
from tests.run_checks import assert_finished_run

TINY = ["--set", "profile=tiny", "--set", "train.progress=false"]


def tiny_args(tmp_path, *extra, seeds="1,2", budget="1000"):
    return ["paper_grid", "--methods", "sac_state", "--tasks", "cartpole_swingup", "--seeds", seeds,
            "--budget", budget, "--runs-root", str(tmp_path / "runs"), "--estimate", "records", *TINY,
            f"hydra.sweep.dir={tmp_path / 'sweep'}", *extra]


def snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


@pytest.mark.integration
def test_relaunch_of_a_finished_sweep_trains_nothing(tmp_path, capsys):
    # first launch: two runs, two at a time (joblib launcher)
    assert main(tiny_args(tmp_path, "--jobs", "2")) == 0
    runs = tmp_path / "runs" / "cartpole_swingup" / "sac_state" / "1k"
    metas = {s: json.loads((runs / f"seed{s}" / "meta.json").read_text()) for s in (1, 2)}
    assert all(m["status"] == "finished" and m["method"] == "sac_state" for m in metas.values())
    for s in (1, 2):
        assert_finished_run(runs / f"seed{s}", 1000, [0, 1000])
    before = snapshot(tmp_path / "runs")
    capsys.readouterr()
    # second launch: the plan says done, nothing is launched, no file changes
    assert main(tiny_args(tmp_path)) == 0
    out = capsys.readouterr().out
    assert "done 2" in out and "nothing to do" in out and "launching" not in out
    assert snapshot(tmp_path / "runs") == before
    assert {s: json.loads((runs / f"seed{s}" / "meta.json").read_text())["end_time"] for s in (1, 2)} == \
        {s: m["end_time"] for s, m in metas.items()}
    # the recorded runs give the time estimate now
    capsys.readouterr()
    assert main(tiny_args(tmp_path, "--dry-run", seeds="1-3")) == 0
    out = capsys.readouterr().out
    assert "new 1" in out and "recorded" in out


@pytest.mark.integration
def test_interrupted_run_resumes_and_completes(tmp_path, capsys):
    from ccfdm.harness.loop import run
    from sweeps.compose import compose_run

    cell = expand(load_spec("paper_grid", methods=["sac_state"], tasks=["cartpole_swingup"], seeds=[1], budget=2000,
                            runs_root=str(tmp_path / "runs"), extra_overrides=TINY[1::2]))[0]

    def stop(env_step, _):
        if env_step == 1000:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run(compose_run(list(cell.overrides)), on_eval=stop)
    assert json.loads((Path(cell.run_dir) / "meta.json").read_text())["status"] == "interrupted"
    plan = make_plan([cell], tmp_path / "runs")
    assert plan.states[0].state == "resume"
    assert main(tiny_args(tmp_path, seeds="1", budget="2000")) == 0
    out = capsys.readouterr().out
    assert "to resume 1" in out and "1 of 1 launched run(s) finished" in out
    meta = json.loads((Path(cell.run_dir) / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["resumed_at_env_step"] is not None
    steps = [line.split(",")[0] for line in (Path(cell.run_dir) / "eval.csv").read_text().splitlines()[1:]]
    assert steps == ["0", "1000", "2000"]  # each evaluation exactly once


def test_a_locked_run_is_left_alone(tmp_path, capsys):
    cells = expand(load_spec("paper_grid", methods=["sac_state"], tasks=["cartpole_swingup"], seeds=[1], budget=1000,
                             runs_root=str(tmp_path / "runs"), extra_overrides=TINY[1::2]))
    with run_lock(cells[0].run_dir) as got:
        assert got
        assert make_plan(cells, tmp_path / "runs").states[0].state == "running"
        assert main(tiny_args(tmp_path, seeds="1")) == 0
        out = capsys.readouterr().out
        assert "running elsewhere 1" in out and "nothing to do" in out
        with run_lock(cells[0].run_dir) as again:  # a second holder is refused
            assert not again
    assert make_plan(cells, tmp_path / "runs").states[0].state == "new"  # the lock died with its holder


def test_a_longer_finished_run_covers_a_shorter_budget(tmp_path):
    """`make reproduce ... BUDGET=100000` after a 500k run: the 100k cell is read from it."""
    run_dir = tmp_path / "runs" / "cartpole_swingup" / "sac_state" / "500k" / "seed1"
    run_dir.mkdir(parents=True)
    (run_dir / "meta.json").write_text(json.dumps({"task": "cartpole_swingup", "method": "sac_state", "seed": 1,
                                                   "env_steps": 500000, "status": "finished"}))
    (run_dir / "eval.csv").write_text("env_step,agent_step,mean_return,std_return,episode_returns,wall_time_s\n"
                                      "100000,12500,1.0,0.0,1.0,1.0\n500000,62500,2.0,0.0,2.0,2.0\n")
    cells = expand(load_spec("paper_grid", methods=["sac_state"], tasks=["cartpole_swingup"], seeds=[1, 2],
                             budget=100_000, runs_root=str(tmp_path / "runs")))
    assert [s.state for s in make_plan(cells, tmp_path / "runs").states] == ["covered", "new"]


def test_make_table_hint_arguments_work(tmp_path, capsys):
    # what `make table` prints for an empty cell: make reproduce TASKS=<t> METHODS=<m> BUDGET=<b>
    argv = ["paper_grid", "--tasks", "walker_walk", "--methods", "ccfdm+no_curiosity", "--budget", "100000",
            "--runs-root", str(tmp_path), "--dry-run", "--estimate", "none"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "new 5" in out and "walker_walk/ccfdm+no_curiosity/100k/seed1" in out


@pytest.mark.parametrize("argv, field", [
    (["no_such_sweep"], "sweep: unknown sweep"),
    (["paper_grid", "--methods", "ccfdm+no_such_ablation"], "unknown ablation"),
    (["paper_grid", "--methods", "no_such_agent"], "unknown agent"),
    (["paper_grid", "--tasks", "no_such_task", "--methods", "sac_state"], "task"),
    (["paper_grid", "--seeds", "x"], "seeds"),
    (["paper_grid", "--budget", "-5"], "budget"),
    (["paper_grid", "--methods", "sac_state", "--set", "seed=3"], "sweep.overrides"),
    (["paper_grid", "--methods", "sac_state", "--set", "agent.no_such_key=1"], "no_such_key"),
    (["paper_grid", "--methods", "sac_state", "hydra/launcher=no_such_launcher"], "no_such_launcher"),
    (["paper_grid", "--methods", "sac_state", "--jobs", "0"], "--jobs"),
])
def test_bad_input_fails_before_any_run(tmp_path, capsys, argv, field):
    assert main(argv + ["--runs-root", str(tmp_path / "runs")]) == 2
    assert field in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def job_plan(tmp_path: Path, seeds) -> Path:
    """A plan file of sac_state cells (run dirs r<seed> under tmp_path), as sweeps.launch writes it."""
    cells = [{"method": "sac_state", "task": "cartpole_swingup", "seed": s, "run_dir": str(tmp_path / f"r{s}"),
              "overrides": ["agent=sac_state", f"seed={s}", f"run_dir={tmp_path / f'r{s}'}"]} for s in seeds]
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"sweep": "x", "cells": cells}))
    return plan


class FinishedRecord:
    """What ccfdm.train.run returns for a finished run, as far as sweeps.job reads it."""
    meta = {"status": "finished"}


def test_job_prints_k_of_n_as_it_starts_and_finishes(tmp_path, capsys, monkeypatch):
    from sweeps import job

    plan = job_plan(tmp_path, (1, 2, 3))
    monkeypatch.setattr("sweeps.job.run", lambda cfg: (tmp_path / "r2" / "meta.json").write_text(
        json.dumps({"status": "finished"})) and FinishedRecord())
    monkeypatch.setattr("sweeps.job.compose_run", lambda overrides: None)
    assert job.run_cell(str(plan), 1) == "finished"
    out = capsys.readouterr().out
    assert "[sweep] 2 of 3 started: sac_state cartpole_swingup seed 2" in out
    assert "[sweep] 2 of 3 finished" in out and "(1 of 3 finished)" in out


def test_recorded_command_lines_are_relative_to_the_project_root():
    from ccfdm.harness.provenance import PROJECT_ROOT as ROOT
    from ccfdm.harness.provenance import portable_argv

    assert portable_argv([f"{ROOT}/sweeps/job.py", f"plan_file={ROOT}/results/sweeps/x/plan.json", "seed=1"]) == \
        ["sweeps/job.py", "plan_file=results/sweeps/x/plan.json", "seed=1"]


def test_a_slurm_job_whose_run_is_done_ignores_the_time_limit_signal(tmp_path, monkeypatch):
    # submitit checkpoints and requeues on SIGUSR2; once the run is done, a late signal must not requeue the job
    from sweeps import job

    plan = job_plan(tmp_path, (1,))
    caught = []

    def training(cfg):
        os.kill(os.getpid(), signal.SIGUSR2)  # during the run: submitit's handler (here, a stand-in) gets it
        return FinishedRecord()

    monkeypatch.setattr("sweeps.job.run", training)
    monkeypatch.setattr("sweeps.job.compose_run", lambda overrides: None)
    monkeypatch.setenv("SLURM_JOB_ID", "7")
    previous = signal.signal(signal.SIGUSR2, lambda *_: caught.append("USR2"))
    try:
        assert job.run_cell(str(plan), 0) == "finished"
        os.kill(os.getpid(), signal.SIGUSR2)  # after it: ignored
        assert caught == ["USR2"]
    finally:
        signal.signal(signal.SIGUSR2, previous)


@pytest.mark.parametrize("queue, tool", [("cpu_campaign", "sweeps.operations.campaign"),
                                         ("gpu_window", "sweeps.operations.gpu_window")])
def test_a_tools_queue_is_not_offered_as_a_sweep(queue, tool, capsys):
    assert main([queue, "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: sweep: {queue} is the queue of {tool}, not a sweep") and err.count("\n") == 1


def test_a_dry_run_lists_the_cells_of_every_agent_of_the_registry_named(tmp_path, capsys):
    assert main(["paper_grid", "--tasks", "cartpole_swingup", "--methods", ",".join(agent_names()), "--seeds", "1",
                 "--budget", "10000", "--runs-root", str(tmp_path), "--dry-run", "--list", "--estimate", "none"]) == 0
    out = capsys.readouterr().out
    assert f"1 tasks x {len(agent_names())} methods x 1 seeds" in out
    for agent in agent_names():
        assert f"cartpole_swingup/{agent}/10k/seed1" in out, agent
    assert not any(tmp_path.iterdir()), "a dry run writes nothing"


@pytest.mark.parametrize("agent", agent_names())
def test_the_estimate_counts_agent_steps_at_the_action_repeat_of_each_run(tmp_path, agent):
    """A finished run of the method on this host gives the pace in agent steps/s; a pending cell's agent steps are its
    budget over the action repeat its run trains at (the task's, or that of an agent's own protocol: drqv2's 2)."""
    root = tmp_path / "runs"
    cells = expand(load_spec("paper_grid", methods=[agent], tasks=["cartpole_swingup"], seeds=[1, 2], budget=10_000,
                             runs_root=str(root)))
    repeat = int(compose_run(list(cells[0].overrides)).action_repeat)
    finished = Path(cells[0].run_dir)
    finished.mkdir(parents=True)
    (finished / "meta.json").write_text(json.dumps({
        "task": "cartpole_swingup", "method": cells[0].method, "seed": 1, "env_steps": 10_000, "status": "finished",
        "action_repeat": repeat, "wall_time_s": 10_000 / repeat / 25.0, "host": socket.gethostname()}))
    plan = make_plan(cells, root)
    assert [s.state for s in plan.states] == ["done", "new"]
    seconds, lines = estimate(plan, "records", probe_seconds=0)
    assert seconds == pytest.approx(10_000 / repeat / 25.0) and "25.0 agent steps/s" in lines[0]


@pytest.mark.integration
def test_every_agent_of_the_registry_is_probed_for_the_estimate(tmp_path, capsys):
    """With no finished run to read, each method's pace is measured on this machine: a real agent, env and replay."""
    assert main(["paper_grid", "--tasks", "cartpole_swingup", "--methods", ",".join(agent_names()), "--seeds", "1",
                 "--budget", "1000", "--runs-root", str(tmp_path), "--dry-run", "--estimate", "probe",
                 "--probe-seconds", "0.5", *TINY]) == 0
    out = capsys.readouterr().out
    for agent in agent_names():
        assert f"  {agent}: " in out and "train / " in out.split(f"  {agent}: ")[1].splitlines()[0], out
    assert "probe failed" not in out

"""Launch a sweep: `python -m sweeps.launch <sweep> [options] [hydra overrides]`.

Prints the plan (runs, which are done, a time estimate), then starts the runs that have no
finished run (resuming interrupted ones) through a Hydra multirun -- one after another by default,
N at a time with --jobs N (hydra/launcher=joblib), or on Slurm with hydra/launcher=slurm.
Asks nothing. Re-launching after a crash or a cluster time-out completes the sweep; finished runs
are never run twice (deterministic run dirs + a lock per run dir).

    python -m sweeps.launch paper_grid
    python -m sweeps.launch paper_grid --tasks cartpole_swingup,walker_walk --methods ccfdm,curl --seeds 1-3
    python -m sweeps.launch no_curiosity --jobs 2
    python -m sweeps.launch paper_grid hydra/launcher=slurm hydra.launcher.partition=gpu
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from ccfdm.harness.loop import Trainer
from sweeps.compose import compose_run
from sweeps.existing_runs import ignore_dir
from sweeps.grid import Cell, Plan, expand, load_spec, make_plan, queue_tool, spec_names, sweep_names
from sweeps.selection import parse_budget, parse_list, parse_seeds


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m sweeps.launch", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("sweep", help=f"one of: {', '.join(sweep_names())}")
    p.add_argument("--tasks", help="comma-separated tasks (default: the sweep's)")
    p.add_argument("--methods", help="comma-separated method labels, e.g. ccfdm,curl,ccfdm+no_curiosity")
    p.add_argument("--seeds", help="comma-separated seeds or ranges, e.g. 1,2,3 or 1-5")
    p.add_argument("--budget", help="env steps per run, e.g. 500000 or 100k (default: the sweep's)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="extra ccfdm.train override for every run (repeatable), e.g. --set device=cuda:0")
    p.add_argument("--runs-root", help="where runs land (default: the sweep's, results/runs)")
    p.add_argument("--jobs", type=int, default=None, help="runs at a time on this machine (joblib launcher)")
    p.add_argument("--estimate", choices=["auto", "records", "probe", "none"], default="auto",
                   help="time estimate from finished runs on this host, else a ~10 s probe (auto)")
    p.add_argument("--probe-seconds", type=float, default=10.0)
    p.add_argument("--retry-failed", action="store_true", help="also resume runs whose status is failed")
    p.add_argument("--dry-run", action="store_true", help="print the plan and stop")
    p.add_argument("--list", action="store_true", help="list every cell of the plan")
    p.add_argument("overrides", nargs="*", help="Hydra overrides for the launcher, e.g. hydra/launcher=slurm "
                                                "hydra.launcher.partition=gpu hydra.launcher.timeout_min=2880")
    return p.parse_intermixed_args(argv)


# ---- time estimate -----------------------------------------------------------------------------
def _recorded_rate(plan: Plan, cell: Cell) -> tuple[float, str] | None:
    """Agent steps per second (evaluations included) of finished runs of this method on this host."""
    host = socket.gethostname()
    rates = []
    for run in plan.existing:
        m = run.meta
        if (m.get("status") != "finished" or m.get("method") != cell.method or m.get("host") != host
                or not m.get("wall_time_s") or not m.get("action_repeat")):
            continue
        if m.get("env_steps", 0) < 50_000 and cell.budget >= 50_000:
            continue  # a smoke run's speed says little about a real one (eval share, warm-up)
        rates.append(m["env_steps"] / m["action_repeat"] / m["wall_time_s"])
    if not rates:
        return None
    return statistics.median(rates), f"recorded: median of {len(rates)} finished run(s) on this host (meta wall_time_s)"


def _probe_rate(cell: Cell, seconds: float) -> tuple[float, float, str]:
    """Time this machine: (train agent steps/s, eval agent steps/s, description). Builds the run's
    env and agent in a temporary dir, fills the replay with a batch of random steps, then times
    act+update+env step for `seconds`, and act+env step for evaluation."""
    with tempfile.TemporaryDirectory() as tmp:
        overrides = [o for o in cell.overrides if not o.startswith("run_dir=")]
        cfg = compose_run(overrides + [f"run_dir={tmp}/probe", "train.progress=false"])
        t = Trainer(cfg)
        env, replay, agent = t.env, t.replay, t.agent
        rng = np.random.default_rng(0)
        state = {"obs": env.reset()}
        replay.add_first(env.last_frame)

        def step(action):
            obs, reward, done, discount = env.step(action)
            replay.add(action, reward, discount, env.last_frame)
            if done:
                obs = env.reset()
                replay.add_first(env.last_frame)
            state["obs"] = obs

        for _ in range(int(cfg.agent.batch_size) + int(cfg.env.frame_stack) + 2):
            step(rng.uniform(-1, 1, env.spec.action_shape).astype(np.float32))
        n, t0 = 0, time.time()
        while n < 3 or (time.time() - t0 < seconds and n < 2000):
            action = agent.act(state["obs"], eval_mode=False)
            agent.update(replay, n * cfg.action_repeat)
            step(action)
            n += 1
        train_rate = n / (time.time() - t0)
        m, t1 = 0, time.time()
        obs = t.eval_env.reset()
        while m < 3 or (time.time() - t1 < min(2.0, seconds / 4) and m < 2000):
            obs, _, done, _ = t.eval_env.step(agent.act(obs, eval_mode=True))
            if done:
                obs = t.eval_env.reset()
            m += 1
        eval_rate = m / (time.time() - t1)
    return train_rate, eval_rate, f"probe on this machine: {n} training steps in {n / train_rate:.1f} s ({cell.task})"


def estimate(plan: Plan, mode: str, probe_seconds: float) -> tuple[float | None, list[str]]:
    """Seconds for the pending cells, run one after another, and a line per method saying how."""
    if mode == "none":
        return None, []
    total, lines, missing = 0.0, [], False
    by_method: dict[str, list] = {}
    for cs in plan.pending:
        by_method.setdefault(cs.cell.method, []).append(cs)
    for method, group in by_method.items():
        cell = group[0].cell
        cfg = None
        rec = _recorded_rate(plan, cell) if mode in ("auto", "records") else None
        secs = 0.0
        if rec is not None:
            rate, how = rec
            for cs in group:
                ar = cs.cell.action_repeat
                secs += (cs.cell.budget - cs.done_env_steps) / ar / rate
            lines.append(f"  {method}: {rate:.1f} agent steps/s -> {_fmt(secs)} ({how})")
        elif mode in ("auto", "probe"):
            try:
                train_rate, eval_rate, how = _probe_rate(cell, probe_seconds)
            except Exception as err:  # an estimate must never stop a launch
                lines.append(f"  {method}: no estimate (probe failed: {type(err).__name__}: {err})")
                missing = True
                continue

            cfg = compose_run(list(cell.overrides))
            every, episodes = int(cfg.train.eval_every_env_steps), int(cfg.train.eval_episodes)
            for cs in group:
                ar = cs.cell.action_repeat
                left = cs.cell.budget - cs.done_env_steps
                n_evals = left // every + (1 if cs.done_env_steps == 0 and cfg.train.eval_at_start else 0)
                secs += left / ar / train_rate + n_evals * episodes * (1000 / ar) / eval_rate
            lines.append(f"  {method}: {train_rate:.1f} train / {eval_rate:.1f} eval agent steps/s -> {_fmt(secs)} "
                         f"({how}; evaluations added)")
        else:
            lines.append(f"  {method}: no estimate (no finished runs of it on this host)")
            missing = True
            continue
        total += secs
    return (None if missing and total == 0 else total), lines


def _fmt(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


# ---- plan printing -----------------------------------------------------------------------------
def print_plan(name: str, spec, plan: Plan, list_all: bool) -> None:
    s = spec.sweep
    states = plan.states
    n = len(states)
    tasks = sorted({c.cell.task for c in states})
    methods = list(dict.fromkeys(c.cell.method for c in states))
    print(f"sweep {name}: {n} runs ({len(tasks)} tasks x {len(methods)} methods x {len(s.seeds)} seeds) "
          f"at {int(s.budget)} env steps, under {plan.runs_root}/")
    counts = {k: len(plan.by_state(k)) for k in ("done", "covered", "running", "failed", "resume", "new")}
    print(f"  done {counts['done'] + counts['covered']} (finished; {counts['covered']} of them read from longer runs), "
          f"running elsewhere {counts['running']}, failed (left alone) {counts['failed']}, "
          f"to resume {counts['resume']}, new {counts['new']}")
    for note in dict.fromkeys(c.cell.note for c in states if c.cell.note):
        print(f"  note: {note}")
    shown = states if list_all else [c for c in states if c.state not in ("done", "covered")][:20]
    for cs in shown:
        print(f"  {cs.state:8s} {cs.cell.task:18s} {cs.cell.method:24s} seed {cs.cell.seed}  {cs.cell.run_dir}"
              + (f"  ({cs.detail})" if cs.detail and cs.state != "done" else ""))
    hidden = len([c for c in states if c.state not in ("done", "covered")]) - len(shown)
    if not list_all and hidden > 0:
        print(f"  ... and {hidden} more (--list shows all)")


# ---- launch ------------------------------------------------------------------------------------
def launch(name: str, cfg, plan: Plan, hydra_overrides: list[str]) -> int:
    pending = plan.pending
    sweep_dir = Path(str(OmegaConf.select(cfg, "hydra.sweep.dir")))
    ignore_dir(Path(*sweep_dir.parts[:2]) if sweep_dir.parts[:2] == ("results", "sweeps") else sweep_dir)
    sweep_dir.mkdir(parents=True, exist_ok=True)
    plan_file = sweep_dir / "plan.json"  # relative to the project root, as the records that name it
    cells = [dict(task=cs.cell.task, method=cs.cell.method, seed=cs.cell.seed, budget=cs.cell.budget,
                  run_dir=cs.cell.run_dir, overrides=list(cs.cell.overrides), command=cs.cell.command())
             for cs in pending]
    plan_file.write_text(json.dumps({"sweep": name, "cells": cells}, indent=1) + "\n")
    cmd = [sys.executable, "-m", "sweeps.job", "--config-name", name, "-m", f"plan_file={plan_file}",
           f"cell=range(0,{len(cells)})", f"hydra.sweep.dir={sweep_dir}", *hydra_overrides]
    print(f"launching {len(cells)} run(s): {shlex.join(cmd)}", flush=True)
    env = dict(os.environ, HYDRA_FULL_ERROR=os.environ.get("HYDRA_FULL_ERROR", "1"))
    return subprocess.call(cmd, env=env)


def main(argv=None) -> int:
    args = parse_args(argv)
    hydra_overrides = list(args.overrides)
    if args.jobs is not None:
        if args.jobs < 1:
            print("error: --jobs: must be >= 1", file=sys.stderr)
            return 2
        if args.jobs > 1 and not any(o.startswith("hydra/launcher=") for o in hydra_overrides):
            hydra_overrides += ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={args.jobs}"]
    if args.sweep in spec_names() and (tool := queue_tool(args.sweep)):
        print(f"error: sweep: {args.sweep} is the queue of {tool}, not a sweep; valid sweeps: "
              f"{', '.join(sweep_names())}", file=sys.stderr)
        return 2
    try:
        spec = load_spec(
            args.sweep, hydra_overrides,
            tasks=parse_list(args.tasks, "tasks"), methods=parse_list(args.methods, "methods"),
            seeds=parse_seeds(args.seeds), budget=parse_budget(args.budget) if args.budget else None,
            extra_overrides=args.set, runs_root=args.runs_root,
        )
        cells = expand(spec)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    plan = make_plan(cells, spec.sweep.runs_root, retry_failed=args.retry_failed)
    print_plan(args.sweep, spec, plan, args.list)
    launcher = OmegaConf.select(spec, "hydra.launcher._target_", default="") or ""
    where = ("Slurm (one array task per run)" if "Slurm" in launcher else
             f"{spec.hydra.launcher.n_jobs} at a time (joblib)" if "Joblib" in launcher else "one after another")
    if plan.pending:
        secs, lines = estimate(plan, args.estimate, args.probe_seconds)
        if lines:
            head = f"estimate: {_fmt(secs)} of compute for the pending runs, one after another" if secs else "estimate:"
            print(head)
            for line in lines:
                print(line)
        print(f"runs: {where}")
    if args.dry_run:
        return 0
    if not plan.pending:
        print("nothing to do: every run of the sweep is finished" +
              (" or left alone (see above)" if len(plan.by_state("done", "covered")) < len(plan.states) else ""))
        return 0
    rc = launch(args.sweep, spec, plan, hydra_overrides)
    after = make_plan([cs.cell for cs in plan.pending], spec.sweep.runs_root)
    unfinished = [cs for cs in after.states if cs.state not in ("done", "covered")]
    print(f"sweep {args.sweep}: {len(plan.pending) - len(unfinished)} of {len(plan.pending)} launched run(s) finished")
    for cs in unfinished:
        print(f"  not finished: {cs.cell.run_dir} ({cs.state}{': ' + cs.detail if cs.detail else ''})")
    if unfinished:
        print("re-run the same command to resume them", file=sys.stderr)
    return 1 if (rc != 0 or unfinished) else 0


if __name__ == "__main__":
    sys.exit(main())

"""The results campaign: a queue of `ccfdm.train` runs trained in the background, at low priority, in a run
store outside the checkout, and harvested into `results/runs` when they finish.

    python -m sweeps.operations.campaign start    [--store DIR] [--sweep cpu_campaign]   (make campaign)
                                                  [--only cartpole_swingup/rad/2] [--workers 1] [--threads 2]
    python -m sweeps.operations.campaign status   [--store DIR]                          (make campaign-status)
    python -m sweeps.operations.campaign stop     [--store DIR] [--timeout S]            (make campaign-stop)
    python -m sweeps.operations.campaign harvest  [--store DIR]                          (make campaign-harvest)

The queue is a sweep spec (`sweeps/cpu_campaign.yaml`): its `queue.order` first, then the other cells seed by
seed in the order of its tasks and methods; `queue.workers` runs train at once, each new one at `queue.threads`
CPU threads (two one-thread runs finish more env steps per hour on 2 cores than one two-thread run). A start
may set its own plan instead: only some runs of the queue (`--only`; the worker stops after them), `--workers`,
`--threads` for the runs it starts; e.g. one run alone at two threads, which finishes sooner, in a sitting.
Each run resumes exactly from its last checkpoint (every 10k env steps), so a killed worker, a new
checkout or a reboot loses at most one checkpoint interval; `start` while a worker runs does nothing and
says so. A finished run keeps its networks (`final_agent.pt`, no optimizers, no replay) in the store for
later evaluations; its replay and training checkpoint are deleted, and it is evaluated under the visual
perturbations of `ccfdm.generalize` (generalization.csv beside its records). `harvest` copies the small records of
finished runs (config.yaml, meta.json, eval.csv, train.csv) into results/runs/<task>/<method>/<budget>/
seed<k> with paths made relative to the project root, and never overwrites a different run there. A run
whose finished records of the same config are already committed there (harvested by an earlier store, e.g.
on another machine) is not trained again.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from omegaconf import OmegaConf

from ccfdm.harness.checkpoints import save_final_agent
from ccfdm.harness.compute import cache_dir, check_threads
from ccfdm.harness.loop import RunOutOfSpace
from ccfdm.harness.provenance import (
    PROJECT_ROOT,
    now_iso,
    run_threads,
    same_settings_where_both_have_them,
    thread_hours,
    training_platforms,
)
from ccfdm.harness.run_record import (
    CHECKPOINT_DIR,
    CONFIG_NAME,
    FINAL_AGENT_NAME,
    FINAL_RECORDING,
    GENERALIZATION_CSV,
    META_NAME,
    STOP_NAME,
    TRAIN_NAME,
    RunRecord,
    eval_returns,
    read_meta,
    read_rows,
)
from sweeps.existing_runs import read_run
from sweeps.grid import Cell, expand, load_spec, load_sweep_config, single_cells
from sweeps.locks import flock, is_locked, lock_held, lock_holder_pid, run_lock
from sweeps.operations.landing import RESULTS_RUNS, land, portable_records, same_run
from sweeps.selection import parse_budget, parse_list, parse_seeds

RESULTS = RESULTS_RUNS


def default_store() -> Path:
    """$CCFDM_CAMPAIGN_STORE, else <the suite's cache dir>/campaign (~/.cache/ccfdm/campaign)."""
    if os.environ.get("CCFDM_CAMPAIGN_STORE"):
        return Path(os.environ["CCFDM_CAMPAIGN_STORE"])
    return cache_dir() / "campaign"


def queue(store: Path, sweep: str, selection: dict):
    """The campaign's cells in training order: first the spec's `queue.order` ("<task>/<method>/<seed>" entries,
    the runs that answer the most), then the others seed by seed in the order of its tasks and methods.
    `queue.extra` adds single runs outside the grid (entries of a method not in sweep.methods), those a selection
    keeps. `selection`: overrides (extra ccfdm.train overrides), tasks, methods, seeds, budget (None: the spec's)."""
    spec = load_spec(sweep, runs_root=str(store / "runs"), extra_overrides=selection.get("overrides"),
                     tasks=selection.get("tasks"), methods=selection.get("methods"), seeds=selection.get("seeds"),
                     budget=selection.get("budget"))
    tasks = [str(t) for t in spec.sweep.tasks]
    methods = [str(m) for m in spec.sweep.methods]
    cells = expand(spec)
    section = spec.get("queue") or {}
    extra = [str(entry) for entry in section.get("extra") or []]
    picked = {k: None if selection.get(k) is None else [str(v) for v in selection[k]] for k in ("tasks", "methods",
                                                                                              "seeds")}
    in_grid = {entry_of(c) for c in cells}  # a selection of the extra's method has it in the grid already
    cells += [c for c in single_cells(spec, extra, "queue.extra") if entry_of(c) not in in_grid
              and all(picked[k] is None or str(v) in picked[k] for k, v in
                     (("tasks", c.task), ("methods", c.method), ("seeds", c.seed)))]
    head = [str(entry) for entry in section.get("order") or []]
    grid = load_sweep_config(sweep).sweep  # before a --tasks or --methods selection
    for entry in head:
        parts = entry.split("/")
        task, method, seed = parts if len(parts) == 3 else ("", "", "")
        if entry in extra:
            continue
        if task not in [str(t) for t in grid.tasks] or method not in [str(m) for m in grid.methods] \
                or not seed.isdigit():
            raise ValueError(f"queue.order: {entry!r} is not <task>/<method>/<seed> of a task in sweep.tasks and "
                             f"a method in sweep.methods, nor one of queue.extra")

    def rank(c: Cell):
        entry = entry_of(c)
        if entry in head:
            return (0, head.index(entry), 0, 0)
        return (1, c.seed, tasks.index(c.task) if c.task in tasks else len(tasks),
                methods.index(c.method) if c.method in methods else len(methods))
    return sorted(cells, key=rank)


def settings(sweep: str, workers=None, threads=None) -> dict:
    """How the worker trains the queue (the spec's `queue` section): `workers` runs at once, each new run at
    `threads` CPU threads (compute.threads; a resumed run keeps its own). `workers` or `threads` given (a start's
    --workers, --threads) replace the spec's for that start."""
    section = load_sweep_config(sweep).get("queue") or {}
    field = {"workers": "--workers" if workers is not None else "queue.workers",
             "threads": "--threads" if threads is not None else "queue.threads"}
    workers = section.get("workers", 1) if workers is None else workers
    threads = section.get("threads", "auto") if threads is None else threads
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"{field['workers']}: must be an integer >= 1, got {workers!r}")
    check_threads(threads, field["threads"])  # what compute.threads accepts: each new run gets it
    return {"workers": workers, "threads": threads}


def entry_of(cell: Cell) -> str:
    """A run's name in `queue.order` and in a start's --only: <task>/<method>/<seed>."""
    return f"{cell.task}/{cell.method}/{cell.seed}"


def only_these(cells: list[Cell], only: list[str] | None) -> list[Cell]:
    """The cells a start's --only names (<task>/<method>/<seed> entries), in the queue's order; all of them for None."""
    if only is None:
        return cells
    known = {entry_of(c) for c in cells}
    for entry in only:
        if entry not in known:
            example = f" (e.g. {entry_of(cells[0])!r})" if cells else ""
            raise ValueError(f"--only: {entry!r} is not <task>/<method>/<seed> of a run in this campaign's "
                             f"queue{example}")
    return [c for c in cells if entry_of(c) in only]


def plan_text(plan: dict) -> str:
    """A worker's plan in words, e.g. '2 at once, new runs at 1 thread' or '..., only cartpole_swingup/rad/2'."""
    shown = f"{plan['workers']} at once, new runs at {plan['threads']} thread{'s' if plan['threads'] != 1 else ''}"
    return shown + (f", only {', '.join(plan['only'])}" if plan.get("only") else "")


def committed(cell: Cell, store: Path, results: Path = RESULTS) -> dict | None:
    """The meta.json of this cell's run if its finished records, of the same config, are committed in
    `results` (its place there mirrors the store's); None otherwise. The same config: the same fingerprint, or a
    recorded config.yaml that differs only by settings added or left out since the run trained."""
    target = results / Path(cell.run_dir).relative_to(store / "runs")
    meta = read_meta(target / META_NAME) if (target / META_NAME).is_file() else None
    if not meta or meta.get("status") != "finished":
        return None
    if meta.get("config_fingerprint") == cell.fingerprint():
        return meta
    recorded = target / CONFIG_NAME
    if recorded.is_file():
        ran = OmegaConf.to_container(OmegaConf.load(recorded), resolve=False)
        if same_settings_where_both_have_them(ran, cell.settings()):
            return meta
    return None


def harvested(meta: dict, target: Path) -> bool:
    """Whether the records of this finished run (its meta.json in the store) are in `target` (its place in
    results/runs) already."""
    return (target / META_NAME).is_file() and same_run(read_meta(target / META_NAME), meta)


def state_path(store: Path) -> Path:
    return store / "campaign.json"


def stop_path(store: Path) -> Path:
    """Present: the worker stops once its current run has (the run checkpoints at its next episode end)."""
    return store / STOP_NAME


def stop(store: Path, timeout: float) -> int:
    """Ask the worker to stop without losing training: the running run checkpoints at its next episode end
    and exits, then the worker exits. Waits up to `timeout` seconds, saying what it waits for."""
    if not lock_held(store / "campaign.lock"):
        print(f"campaign: no worker running on {store}; nothing to stop")
        return 0
    running = [Path(r) for r in json.loads(state_path(store).read_text())["runs"] if is_locked(r)]
    stop_path(store).write_text(time.strftime("%F %T") + "\n")
    for run_dir in running:
        RunRecord(run_dir).stop_path.write_text(time.strftime("%F %T") + "\n")
    print(f"campaign: asked {', '.join(str(r) for r in running) or 'the worker'} to stop at the next episode end",
          flush=True)
    deadline = time.time() + timeout
    while lock_held(store / "campaign.lock"):
        if time.time() > deadline:
            print(f"campaign: the worker is still running after {timeout:.0f} s (it stops at the run's next "
                  "episode end); `make campaign-status` shows it", file=sys.stderr)
            return 1
        time.sleep(2)
    print("campaign: stopped; `make campaign` resumes from the checkpoint just written")
    return 0


# ---- start / worker --------------------------------------------------------------------------------
def start(store: Path, sweep: str, selection: dict, workers=None, threads=None, only: list[str] | None = None) -> int:
    """Leave a worker training the queue in the background. `workers`, `threads` (None: the spec's) and `only`
    (<task>/<method>/<seed> entries; None: every run) are this start's plan; the next start sets its own."""
    cells = queue(store, sweep, selection)  # validates every run's config before anything starts
    plan = {**settings(sweep, workers, threads), "only": only}
    chosen = only_these(cells, only)
    store.mkdir(parents=True, exist_ok=True)
    known = state_path(store)
    if not (store / "runs").is_dir():
        print(f"campaign: no run store at {store} (a new machine or a first start): starting the queue from the top "
              f"(runs committed in results/runs already are not trained again)")
    old = json.loads(known.read_text()) if known.exists() else {}
    unselected = {"tasks": None}  # a store recorded before a field was selectable selected all of it
    if old and (old.get("sweep") != sweep or {**unselected, **old.get("selection", {})} != selection):
        print(f"error: --store: {store} belongs to campaign {old.get('sweep')!r} with {old.get('selection')}; "
              f"use another store", file=sys.stderr)
        return 2

    def record(plan_in_force: dict | None) -> None:
        known.write_text(json.dumps({"sweep": sweep, "selection": selection, "runs": [c.run_dir for c in cells],
                                     "plan": plan_in_force}, indent=1) + "\n")
    record(old.get("plan"))  # the store is this campaign's from now on; a running worker keeps its plan
    for line in found_unfinished(chosen):
        print(f"campaign: found {line}")
    with flock(store / "campaign.lock") as got:
        if not got:
            print(f"campaign: a worker is already running on {store}; nothing started (make campaign-status; "
                  f"make campaign-stop first to start it with another plan)")
            return 0
        record(plan)
    # A stop asked for earlier and never carried out (its worker died first) must not stop this one.
    for path in [stop_path(store)] + [RunRecord(c.run_dir).stop_path for c in cells]:
        path.unlink(missing_ok=True)
    with open(store / "campaign.log", "ab") as log_file:  # the worker holds its own copy of the descriptor
        proc = subprocess.Popen(
            [sys.executable, "-m", "sweeps.operations.campaign", "worker", "--store", str(store)],
            cwd=PROJECT_ROOT, stdout=log_file, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True, preexec_fn=lowest_priority)
    print(f"campaign: worker {proc.pid} started at {priority_of(proc.pid)} on {store} "
          f"({len(cells)} runs in the queue; {plan_text(plan)}); log {store / 'campaign.log'}")
    return 0


def found_unfinished(cells: list[Cell]) -> list[str]:
    """What a start finds of the runs that did not finish, one line each: a run left "running" with no process
    holding it (its worker was lost, e.g. killed), interrupted or failed; where its last checkpoint stands."""
    lines = []
    for cell in cells:
        run = read_run(Path(cell.run_dir))
        if run is None or run.status == "finished" or is_locked(cell.run_dir):
            continue
        segments = run.meta.get("segments") or [{}]
        checkpoint = (segments[-1].get("env_steps") or [0, 0])[1]
        what = {"running": "left running by a lost process", "failed": "failed (not retried)"}.get(run.status,
                                                                                                  run.status)
        action = "skipped" if run.status == "failed" else f"resumes from its checkpoint at env step {checkpoint}"
        lines.append(f"{Path(cell.run_dir).relative_to(Path(cell.run_dir).parents[3])}: {what}; {action}")
    return lines


def lowest_priority() -> None:
    """Nice 19 for this process and, where the kernel groups processes by session for scheduling (Linux
    autogroup), for its session's group: otherwise a new session competes as an equal with every other
    one, whatever its processes' nice value."""
    os.nice(19 - os.nice(0))
    # no autogroup scheduling here (or no say in it): `start` reports the group's nice value
    with contextlib.suppress(OSError):
        Path("/proc/self/autogroup").write_text("19")


def priority_of(pid: int) -> str:
    """How a process is ranked by the scheduler, e.g. 'nice 19 (its session's group: nice 19)'."""
    shown = f"nice {os.getpriority(os.PRIO_PROCESS, pid)}"
    try:
        return f"{shown} (its session's group: nice {Path(f'/proc/{pid}/autogroup').read_text().split()[-1]})"
    except (OSError, IndexError):
        return shown


_LOG_LOCK = threading.Lock()


def log(message: str) -> None:
    """One time-stamped line of the worker's log (its stdout: campaign.log in the store), written in one piece:
    the slots' threads log at once, and print's separate write of the line end ran two lines together."""
    line = f"[campaign] {time.strftime('%F %T')} {message}\n"
    with _LOG_LOCK:
        sys.stdout.write(line)
        sys.stdout.flush()


def worker(store: Path, results: Path = RESULTS) -> int:
    """Train the queue recorded in the store (the process `start` leaves behind) by its start's plan: `workers`
    runs at once (the spec's `queue.workers` unless the start said otherwise), only the runs the start named
    if it named any, each slot taking the next run of the queue when its own ends, skipping runs whose finished records
    are committed in `results` already. A stop (STOP in the store) lets every running run checkpoint and end;
    no slot takes another run."""
    state = json.loads(state_path(store).read_text())
    with flock(store / "campaign.lock", owner_note=True) as got:
        if not got:
            print("campaign: another worker holds the store; exiting")
            return 0
        plan = state.get("plan") or {**settings(state["sweep"]), "only": None}  # a store started before plans
        cells = iter(only_these(queue(store, state["sweep"], state["selection"]), plan["only"]))
        take, children, stopping = threading.Lock(), set(), threading.Event()

        def next_cell() -> Cell | None:
            with take:
                if stopping.is_set() or stop_path(store).exists():
                    return None
                return next(cells, None)

        def on_sigterm(signum, frame):  # each run resumes from its last checkpoint next time
            stopping.set()
            for p in list(children):
                p.send_signal(signal.SIGTERM)
            raise SystemExit(128 + signum)

        def slot() -> None:
            while (cell := next_cell()) is not None:
                if train_cell(cell, store, results, plan["threads"], children) == RunOutOfSpace.exit_code:
                    # every run after it would fail the same way: the running ones end, no slot takes another
                    log(f"no space left on {store}; stopping: free space and `make campaign` resumes")
                    stopping.set()

        signal.signal(signal.SIGTERM, on_sigterm)
        slots = [threading.Thread(target=slot, daemon=True) for _ in range(plan["workers"])]
        for t in slots:
            t.start()
        for t in slots:
            while t.is_alive():  # join with a timeout: SIGTERM is handled between waits
                t.join(timeout=1.0)
        if stop_path(store).exists():
            stop_path(store).unlink()
            log("stopped as asked; `make campaign` resumes")
            return 0
        if stopping.is_set():  # a run found no space left on the store
            log(f"stopped: no space left on {store}")
            return 1
        log("queue done")
    return 0


def train_cell(cell: Cell, store: Path, results: Path, threads, children: set) -> int | None:
    """One run of the queue, start to end: trained (or resumed) unless finished, failed or committed already,
    then its networks kept and its generalization evaluated. The training process's exit code (None: none ran)."""
    run = read_run(Path(cell.run_dir))
    if run is not None and run.status == "finished":
        after_finish(Path(cell.run_dir))
        return
    if run is not None and run.status == "failed":
        log(f"{cell.run_dir}: failed earlier ({run.meta.get('failure')}); skipped")
        return
    if run is None and (done := committed(cell, store, results)):
        log(f"{cell.run_dir}: finished and committed already (final eval {done.get('final_eval'):.1f}, trained "
            f"{done.get('start_time')}); skipped")
        return
    with run_lock(cell.run_dir) as mine:
        if not mine:
            log(f"{cell.run_dir}: locked by another process; skipped")
            return
        # A new run gets the campaign's thread count; a resumed one keeps the count it started with.
        thread_override = [f"compute.threads={threads}"] if run is None and threads != "auto" else []
        log(f"{cell.method} {cell.task} seed {cell.seed}: {'resuming' if run else 'starting'} {cell.run_dir}")
        child = subprocess.Popen([sys.executable, "-m", "ccfdm.train", *cell.overrides, *thread_override,
                                  "train.progress=false"], cwd=PROJECT_ROOT)
        children.add(child)
        rc = child.wait()
        children.discard(child)
    log(f"{cell.run_dir}: exit {rc}")
    run = read_run(Path(cell.run_dir))
    if run is not None and run.status == "finished":
        after_finish(Path(cell.run_dir))
    return rc


def after_finish(run_dir: Path) -> None:
    """What a finished run's slot does before it takes the next run: keep its networks, evaluate it under the
    visual perturbations, record its final agent. Each is done once; a slot that died between them does the
    rest."""
    finalize(run_dir)
    generalize(run_dir)
    record_final(run_dir)


def finalize(run_dir: Path) -> None:
    """Keep a finished run's networks (final_agent.pt), drop its replay and training checkpoint."""
    if save_final_agent(run_dir) is None:
        return
    for path in (run_dir / CHECKPOINT_DIR).iterdir():
        if path.name != ".sweep.lock":
            shutil.rmtree(path) if path.is_dir() else path.unlink()


def generalize(run_dir: Path) -> None:
    """Evaluate a finished pixel run under the visual perturbations (ccfdm.generalize), once. A run on states
    (its config's agent.obs_type) sees no pixels to perturb."""
    config = OmegaConf.load(run_dir / CONFIG_NAME) if (run_dir / CONFIG_NAME).is_file() else None
    if (run_dir / GENERALIZATION_CSV).exists() or config is None or config.agent.obs_type != "pixels":
        return
    log(f"{run_dir}: generalization evaluation")
    rc = subprocess.run([sys.executable, "-m", "ccfdm.generalize", str(run_dir)], cwd=PROJECT_ROOT).returncode
    log(f"{run_dir}: generalization exit {rc}")


def record_final(run_dir: Path) -> None:
    """The final agent's Rerun recording (`python -m ccfdm.view --final`: the first episode of its last evaluation,
    frames JPEG-compressed), once; harvested into results/runs with the run's records."""
    if (run_dir / FINAL_RECORDING).exists() or not (run_dir / FINAL_AGENT_NAME).exists():
        return
    log(f"{run_dir}: final agent's recording")
    rc = subprocess.run([sys.executable, "-m", "ccfdm.view", str(run_dir), "--final"], cwd=PROJECT_ROOT,
                        stdout=subprocess.DEVNULL).returncode
    log(f"{run_dir}: final recording exit {rc}")


# ---- status ------------------------------------------------------------------------------------------
def recent_speed(rows: list[dict], segment_start: int, window: int = 5) -> float:
    """Env steps per second over the last `window` training rows of the current segment (NaN if under two).

    A row's steps_per_s counts from the segment's start, warm-up (random actions, no updates) and
    evaluations included, so early in a run it overstates the pace of what is left; each row's seconds
    into the segment follow from it, and their differences give the recent pace."""
    points = [(int(float(r["env_step"])), float(r["steps_per_s"])) for r in rows
              if r.get("steps_per_s") and float(r["steps_per_s"]) > 0 and int(float(r["env_step"])) > segment_start]
    points = [(step, (step - segment_start) / pace) for step, pace in points[-window:]]
    if len(points) < 2 or points[-1][1] <= points[0][1]:
        return float("nan")
    return (points[-1][0] - points[0][0]) / (points[-1][1] - points[0][1])


def status(store: Path, results: Path = RESULTS) -> int:
    known = state_path(store)
    if not known.exists():
        print(f"campaign: no campaign in {store} (make campaign starts one)")
        return 0
    state = json.loads(known.read_text())
    worker_alive, worker_pid = lock_held(store / "campaign.lock"), lock_holder_pid(store / "campaign.lock")
    load = os.getloadavg()
    worker_state = ("not running" if not worker_alive else f"running at {priority_of(worker_pid)}" if worker_pid
                    else "running on another host")
    print(f"campaign {state['sweep']} in {store}: worker {worker_state}; "
          f"machine load {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1/5/15 min) on {os.cpu_count()} cores")
    if state.get("plan"):
        print(f"plan of its last start: {plan_text(state['plan'])}")
    use = cores_in_use(worker_pid) if worker_pid else None
    if use:
        print(f"cores busy over the last {use['seconds']:.0f} s: {use['campaign']:.2f} the campaign "
              f"(worker {worker_pid} and its runs), {use['other']:.2f} other processes")
    print(f"{'run':<52} {'status':<11} {'env step':>9} {'last eval':>10} {'env st/s':>9} {'ETA':>8}")
    for row in run_rows(store, state, results):
        if row["status"] == "committed":
            print(f"{row['name']:<52} {'committed':<11} {row['env_step']:>9} {row['last_eval']:>10.1f}")
        elif row["status"] == "queued":
            print(f"{row['name']:<52} {'queued':<11}")
        else:
            last_eval = "-" if row["last_eval"] is None else f"{row['last_eval']:.1f}"
            pace, eta = pace_and_eta(row)
            print(f"{row['name']:<52} {row['status']:<11} {row['env_step']:>9} {last_eval:>10} {pace:>9} {eta:>8}")
    return 0


def pace_and_eta(row: dict) -> tuple[str, str]:
    """A run row's recent pace (env steps/s) and the time to its budget at that pace, as shown ('-' where the
    run has finished or logged too few training rows in its last segment: the warm-up logs none)."""
    if row["status"] in ("committed", "queued", "finished") or not row["speed"] > 0:
        return "-", "-"
    return f"{row['speed']:.1f}", _fmt(row["remaining"] / row["speed"])


def run_rows(store: Path, state: dict, results: Path = RESULTS) -> list[dict]:
    """Each run of the queue as its records show it: name, status (committed: its records are in results/runs;
    queued, finished, running, stopped, interrupted, failed), env step, last evaluation, recent pace, env steps
    left, and its meta.json."""
    rows = []
    cells: dict[str, Cell] = {}  # composed only if a queued run may be committed already (seconds per cell)
    for run_dir in map(Path, state["runs"]):
        run = read_run(run_dir)
        name = str(run_dir.relative_to(store / "runs")) if run_dir.is_relative_to(store / "runs") else str(run_dir)
        if run is None:
            if not cells and (results / name / META_NAME).is_file():
                cells = {c.run_dir: c for c in queue(store, state["sweep"], state["selection"])}
            done = committed(cells[str(run_dir)], store, results) if str(run_dir) in cells else None
            rows.append({"name": name, "status": "committed" if done else "queued", "meta": done or {},
                         "env_step": done.get("env_steps", 0) if done else 0,
                         "last_eval": done.get("final_eval") if done else None, "speed": float("nan"),
                         "remaining": 0})
            continue
        meta = run.meta
        train_rows = read_rows(run_dir / TRAIN_NAME)
        evals = eval_returns(run_dir)
        step = int(float(train_rows[-1]["env_step"])) if train_rows else 0
        segments = meta.get("segments") or []
        if segments:  # a stopped run's checkpoint is past its last logged training row
            step = max(step, int(segments[-1]["env_steps"][1]))
        if meta.get("status") == "finished":
            step = int(meta.get("env_steps", step))
        shown = meta.get("status", "?")
        if shown == "running" and not is_locked(run_dir):
            shown = "stopped"  # killed or interrupted: resumes from its checkpoint
        if shown == "finished" and harvested(meta, results / name):
            shown = "committed"  # its records are in results/runs, as a run harvested by another store's are
        rows.append({"name": name, "status": shown, "meta": meta, "env_step": step,
                     "last_eval": evals[max(evals)] if evals else None,
                     "speed": recent_speed(train_rows, int(meta.get("resumed_at_env_step") or 0)),
                     "remaining": int(meta.get("env_steps", 0)) - step})
    return rows


def progress_page(store: Path, results: Path = RESULTS) -> Path | None:
    """results/campaign.md: the queue as the run records show it at this harvest (status, env step, last
    evaluation, pace and ETA as `status` shows them, wall time, threads, CPU platforms, and the commits each
    segment trained under). No paths of this machine."""
    known = state_path(store)
    if not known.exists():
        return None
    state = json.loads(known.read_text())
    lines = ["# The CPU campaign, as its run records show it", "",
             "Written by `make campaign-harvest` (`python -m sweeps.operations.campaign harvest`) from the store of "
             "campaign "
             f"`{state['sweep']}` (`sweeps/{state['sweep']}.yaml`); `make campaign-status` shows the live state. "
             "Finished runs' records are in `results/runs`; the order and the thread counts: `docs/campaign.md`.",
             "", "A run not finished shows its pace over the last training rows of its last segment (env steps/s) and "
             "the campaign time to its budget at that pace (ETA); wall time is a finished run's. CPU hours: the "
             "thread-hours of the run's kept work, each launch's time to its last checkpoint times its threads "
             "(`ccfdm.harness.provenance.thread_hours`).",
             "", f"Harvested {now_iso()}.",
             "", "| run | status | env step | last eval | env st/s | ETA | wall time | CPU hours | threads | "
             "CPU platform | segments (commit: env steps) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in run_rows(store, state, results):
        meta = row["meta"]
        segments = "; ".join(f"{str(seg.get('commit'))[:10]}: {seg['env_steps'][0]}-{seg['env_steps'][1]}"
                             for seg in meta.get("segments") or [] if isinstance(seg, dict) and "env_steps" in seg)
        wall = meta.get("wall_time_s")
        cpu_hours = thread_hours(meta) if meta else None
        threads = run_threads(meta) if meta else None
        platforms = training_platforms(meta).replace(";", ", then ") if meta else ""
        last = "-" if row["last_eval"] is None else f"{row['last_eval']:.1f}"
        pace, eta = pace_and_eta(row)
        lines.append(f"| {row['name']} | {row['status']} | {row['env_step'] if row['status'] != 'queued' else '-'} | "
                     f"{last} | {pace} | {eta} | {_fmt(wall) if wall else '-'} | "
                     f"{f'{cpu_hours:.1f}' if cpu_hours is not None else '-'} | {threads or '-'} | "
                     f"{platforms or '-'} | {segments or '-'} |")
    path = results.parent / "campaign.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def cores_in_use(worker_pid: int, seconds: float = 2.0) -> dict | None:
    """Cores busy over `seconds`, measured from the process table: the campaign's (the worker and every
    process under it) and all other processes'. None if the worker is gone."""
    import psutil  # only the status line measures processes

    def campaign_cpu_seconds() -> float:
        worker = psutil.Process(worker_pid)
        total = 0.0
        for proc in [worker, *worker.children(recursive=True)]:
            try:
                times = proc.cpu_times()
                total += times.user + times.system
            except psutil.NoSuchProcess:  # a child that ended between the listing and the reading
                pass
        return total

    def busy_cpu_seconds() -> float:  # all cores; Linux counts guest time inside user and nice already
        times = psutil.cpu_times()
        return sum(getattr(times, f, 0.0) for f in ("user", "nice", "system", "irq", "softirq", "steal"))

    try:
        campaign0, busy0, t0 = campaign_cpu_seconds(), busy_cpu_seconds(), time.monotonic()
        time.sleep(seconds)
        campaign1, busy1, t1 = campaign_cpu_seconds(), busy_cpu_seconds(), time.monotonic()
    except psutil.NoSuchProcess:
        return None
    campaign_cores = max(campaign1 - campaign0, 0.0) / (t1 - t0)
    busy_cores = max(busy1 - busy0, 0.0) / (t1 - t0)
    return {"seconds": t1 - t0, "campaign": campaign_cores, "other": max(busy_cores - campaign_cores, 0.0)}


def _fmt(seconds: float) -> str:
    h, m = divmod(int(seconds) // 60, 60)
    return f"{h}h{m:02d}m"


# ---- harvest -------------------------------------------------------------------------------------------
def harvest(store: Path, results: Path = RESULTS) -> list[Path]:
    """Copy each finished run's records into results/runs (same layout as the store; `landing.land`); returns the
    new ones."""
    known = state_path(store)
    if not known.exists():
        print(f"campaign: no campaign in {store}; nothing to harvest")
        return []
    new = []
    for run_dir in map(Path, json.loads(known.read_text())["runs"]):
        run = read_run(run_dir)
        if run is None or run.status != "finished":
            continue
        rel = run_dir.relative_to(store / "runs")
        target_rel = f"results/runs/{rel}"  # the record's name in the project, wherever `results` is
        try:
            landed = land(results / rel, portable_records(run_dir, target_rel))
        except ValueError as err:  # a damaged record: nothing of the run lands
            print(f"campaign: {target_rel} not harvested: {err}")
            continue
        if landed == "other run":
            print(f"campaign: {target_rel} holds another run; left as it is (not harvested: {run_dir})")
        elif landed == "updated":  # the same run: evaluations made after it finished (generalization)
            print(f"campaign: updated {target_rel}")
        elif landed == "new":
            print(f"campaign: harvested {target_rel} (final eval {run.meta.get('final_eval'):.1f})")
            new.append(results / rel)
    page = progress_page(store, results)
    if page is not None:
        print(f"campaign: wrote {page.name} beside {results.name}/ (the queue as its records show it)")
    return new


def as_count(text: str | None):
    """A command line's count: an int where it reads as one, else as given (the settings' checks name the field)."""
    return int(text) if text is not None and text.strip().isdigit() else text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("command", choices=("start", "status", "stop", "harvest", "worker"))
    p.add_argument("--timeout", type=float, default=900.0, help="stop: seconds to wait for the worker (default 900)")
    p.add_argument("--store", type=Path, default=None, help="run store (default: $CCFDM_CAMPAIGN_STORE or "
                   "~/.cache/ccfdm/campaign)")
    p.add_argument("--sweep", default="cpu_campaign", help="the sweep spec of the queue (sweeps/<name>.yaml)")
    p.add_argument("--tasks", default=None, help="a subset of the spec's tasks, comma-separated")
    p.add_argument("--methods", default=None, help="a subset of the spec's methods, comma-separated")
    p.add_argument("--seeds", default=None, help="seeds instead of the spec's, e.g. 1-3 or 1,4")
    p.add_argument("--budget", default=None, help="env steps instead of the spec's, e.g. 100k")
    p.add_argument("--override", action="append", default=[], help="extra ccfdm.train override for every run")
    p.add_argument("--only", default=None, help="start: train only these runs of the queue, comma-separated "
                   "<task>/<method>/<seed> (e.g. cartpole_swingup/rad/2), then stop")
    p.add_argument("--workers", default=None, help="start: runs at once instead of the spec's queue.workers")
    p.add_argument("--threads", default=None, help="start: CPU threads of each new run (auto or N) instead of "
                   "the spec's queue.threads; a resumed run keeps its own")
    args = p.parse_args(argv)
    store = (args.store or default_store()).resolve()
    try:
        if args.command == "start":
            selection = {"overrides": args.override, "tasks": parse_list(args.tasks, "--tasks"),
                         "methods": parse_list(args.methods, "--methods"),
                         "seeds": parse_seeds(args.seeds, "--seeds"),
                         "budget": parse_budget(args.budget, "--budget") if args.budget else None}
            return start(store, args.sweep, selection, workers=as_count(args.workers),
                         threads=as_count(args.threads), only=parse_list(args.only, "--only"))
        if args.command == "worker":
            return worker(store)
        if args.command == "status":
            return status(store)
        if args.command == "stop":
            return stop(store, args.timeout)
        harvest(store)
        return 0
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

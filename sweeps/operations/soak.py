"""`make soak`: faults injected into real runs (tiny profile, real dm_control frames), and what survived them, as a
record: results/soak/soak-<date>.json and a one-screen summary.

Scenarios (each against real `ccfdm.train` processes, compared with an uninterrupted run of the same command):

    kill9     SIGKILL at random moments of one pixel run and one sac_state run, and at the failpoints inside a
              checkpoint write and inside an evaluation (ccfdm.harness.faults); after each kill the same command
              resumes, and the finished run's eval.csv and train.csv (timing columns aside) equal the reference's.
              Steps lost per kill: the furthest env step its CSVs had reached less the checkpoint it resumed from.
    signals   SIGTERM and SIGINT at random moments: the run exits within seconds as `interrupted`, one line, no
              traceback, and resumes to the reference's records.
    disk_full the run directory on a size-limited tmpfs that fills while the run writes: one line naming the path
              and the cause, the previous checkpoint loads, and after the tmpfs grows the same command resumes to
              the reference's records (needs root to mount; skipped, saying so, without it).
    damaged   an interrupted run's latest.pt, eval.csv, meta.json and config.yaml truncated or bit-flipped: the same
              command refuses in one line naming the file, and changes no file of the run; a finished run's eval.csv
              and train.csv damaged: `make table` skips the run naming the file, the campaign's harvest refuses it;
              undamaged (the control), it lands as the very records its meta.json's digests vouch for.
    nonfinite the 150th sampled batch's rewards made NaN (failpoint `replay.reward@150`: the replay's `sample`
              wrapped by `poison_replay_rewards`, ccfdm.harness.faults), so that update's critic loss is NaN: the run
              fails naming `critic_loss` and the update, and keeps its last good checkpoint.
    study_journal, study_postgresql
              an Optuna worker (`sweeps.tune`, journal file; PostgreSQL with --postgres URL) killed with SIGKILL
              mid-trial: the same command finishes the study, the killed trial FAIL and retried once with its
              parameters in its run dirs (resumed from their checkpoint), no trial counted twice.
    postgres_restart
              with --postgres and --postgres-restart COMMAND: the server restarted under a running study; its worker
              goes on or exits with one line, and the same command finishes the study, no trial counted twice.
    campaign  the campaign's worker and its run killed with SIGKILL while the worker holds the store's lock: the
              next start says what it found, and the run resumes from its checkpoint.
    campaign_disk_full
              the campaign's store on a tmpfs that fills: the worker stops the queue saying so, the run keeps its
              previous checkpoint, and once the tmpfs grows the next start resumes it.

    python -m sweeps.operations.soak [--kills 20] [--signals 6] [--seed 0] [--out results/soak] [--work DIR]
                                     [--postgres postgresql://... [--postgres-restart COMMAND]]
                                     [--only kill9,signals,...] [--references DIR]

Each scenario draws its moments from its own generator (the seed and its name), so `--only` runs a scenario as the
whole soak would; `--references DIR` trains the uninterrupted runs there once and reuses them in later soaks.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

from ccfdm.harness.faults import FAILPOINT_ENV
from ccfdm.harness.loop import RunOutOfSpace
from ccfdm.harness.provenance import PROJECT_ROOT, git_state, now_iso
from ccfdm.harness.run_record import (
    CHECKPOINT_DIR,
    CHECKPOINT_NAME,
    CONFIG_NAME,
    EVAL_NAME,
    META_NAME,
    STOP_NAME,
    TRAIN_NAME,
    atomic_write_text,
    check_finished_digests,
    read_meta,
    read_rows,
)
from ccfdm.harness.runtime import cpu_platform, library_versions
from sweeps.locks import lock_holder_pid

SOAK_DIR = PROJECT_ROOT / "results" / "soak"
COMMON = ["profile=tiny", "task=cartpole_swingup", "compute.conv_chunk=0", "compute.channels_last=false",
          "train.progress=false", "train.tensorboard=false"]
# The two kinds of run the scenarios train: agent and env steps (the state run's steps are cheap, so it lasts about
# as long as the pixel run and random kills spread over a comparable span).
AGENTS = {"pixel": "rad", "state": "sac_state"}
BUDGETS = {"pixel": 3000, "state": 20000}
RESTART_TRIAL_BUDGET = 2000  # env steps per trial of the PostgreSQL-restart study: long enough that it lands mid-trial
STARTUP_S = 4.0  # about what a ccfdm.train process takes here before its first step
UNTIMED = {EVAL_NAME: {"wall_time_s"}, TRAIN_NAME: {"steps_per_s"}}  # columns that measure the clock, not the run
EXIT_WITHIN_S = 10.0  # SIGTERM / SIGINT: the process must be gone this soon
SIGNAL_WINDOW_S = 6.0  # a signal lands at most this long after the run's start-up


def run_overrides(kind: str) -> list[str]:
    return [*COMMON, f"agent={AGENTS[kind]}", f"env_steps={BUDGETS[kind]}"]


def command(run_dir: Path, kind: str) -> list[str]:
    return [sys.executable, "-m", "ccfdm.train", *run_overrides(kind), f"run_dir={run_dir}"]


def launch(run_dir: Path, kind: str, failpoint: str | None = None) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != FAILPOINT_ENV}
    if failpoint:
        env[FAILPOINT_ENV] = failpoint
    return subprocess.Popen(command(run_dir, kind), cwd=PROJECT_ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)


def train_to_end(run_dir: Path, kind: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run(command(run_dir, kind), cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=timeout,
                          env={k: v for k, v in os.environ.items() if k != FAILPOINT_ENV})


def rows(path: Path) -> list[dict]:
    """The record CSV's rows without the columns that measure the clock."""
    return [{k: v for k, v in r.items() if k not in UNTIMED[path.name]} for r in read_rows(path)]


def meta_of(run_dir: Path) -> dict:
    try:
        return read_meta(run_dir / META_NAME)
    except (OSError, ValueError):
        return {}


def furthest_step(run_dir: Path) -> int:
    """The furthest env step the run's CSVs reached (what a kill can lose back to the checkpoint)."""
    steps = [int(r["env_step"]) for name in (EVAL_NAME, TRAIN_NAME) for r in rows(run_dir / name)]
    return max(steps, default=0)


def checkpoint_step(run_dir: Path) -> int | None:
    import torch

    path = run_dir / CHECKPOINT_DIR / CHECKPOINT_NAME
    if not path.exists():
        return None
    return int(torch.load(path, map_location="cpu", weights_only=False)["counters"]["env_step"])


def records_differing(run_dir: Path, reference: Path) -> list[str]:
    """The record files whose rows differ from the reference's (timing columns aside); [] if all equal."""
    return [name for name in (EVAL_NAME, TRAIN_NAME) if rows(run_dir / name) != rows(reference / name)]


def digest(run_dir: Path) -> dict[str, str]:
    return {str(p.relative_to(run_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(run_dir.rglob("*")) if p.is_file() and not p.name.startswith(".")}


def finish(run_dir: Path, kind: str, reference: Path, result: dict) -> None:
    """Resume to the end and compare with the reference; failures named in `result`."""
    done = train_to_end(run_dir, kind)
    status = meta_of(run_dir).get("status")
    if done.returncode != 0 or status != "finished":
        result["failures"].append(f"{run_dir.name}: the last resume exited {done.returncode} with status {status}: "
                                  f"{(done.stderr.strip().splitlines() or ['?'])[-1]}")
        return
    differ = records_differing(run_dir, reference)
    if differ:
        result["failures"].append(f"{run_dir.name}: {', '.join(differ)} differ from the uninterrupted run's")


def new_result(name: str) -> dict:
    return {"scenario": name, "injections": 0, "passes": 0, "failures": [], "env_steps_lost": [], "seconds": 0.0}


# ---- scenarios -------------------------------------------------------------------------------------------
def scenario_kill9(work: Path, references: dict[str, Path], kills: int, rng: random.Random) -> dict:
    result = new_result("kill9")
    per_kind = {"pixel": kills - kills // 2, "state": kills // 2}
    for kind, count in per_kind.items():
        span = references[kind + "_seconds"]
        # first at the failpoints (inside a checkpoint write, inside an evaluation), then at random moments of what
        # is left of the run (so the kills spread over all of it); a run that finishes first is compared with the
        # reference and the rest land on a new one
        plan = ["checkpoint.write@2", "evaluation.row@2"][:count] + [None] * max(0, count - 2)
        attempt, runs = 0, 0
        while plan and attempt < 3 * count:
            attempt += 1
            run_dir = work / f"kill9-{kind}-{runs}"
            done_before = result["injections"]
            while plan and meta_of(run_dir).get("status") != "finished":
                failpoint = plan[0]
                left = 1 - (checkpoint_step(run_dir) or 0) / BUDGETS[kind]
                proc = launch(run_dir, kind, failpoint)
                if failpoint is None:
                    time.sleep(rng.uniform(1.0, STARTUP_S + max(span - STARTUP_S, 1.0) * left))
                    if proc.poll() is None:
                        proc.kill()
                proc.wait(timeout=900)
                if proc.returncode != -signal.SIGKILL:  # finished before the moment came: no injection
                    continue
                plan.pop(0)
                result["injections"] += 1
                reached, resumed_from = furthest_step(run_dir), checkpoint_step(run_dir)
                result["env_steps_lost"].append(reached - (resumed_from or 0))
                result.setdefault("points", []).append(failpoint or "random")
            injected, before = result["injections"] - done_before, len(result["failures"])
            finish(run_dir, kind, references[kind], result)
            if len(result["failures"]) == before:
                result["passes"] += injected
            runs += 1
        if plan:
            result["failures"].append(f"{kind}: {len(plan)} of {count} kills never landed")
    return result


def signal_exit_problems(sig: signal.Signals, returncode: int, took: float, err: str, status: str | None,
                         had_meta: bool) -> list[str]:
    """What is wrong with how a run ended after `sig` ([] if nothing): it must exit 130 or 143 within EXIT_WITHIN_S,
    its last line naming the signal, no traceback, its meta.json saying "interrupted". A run signalled before it
    wrote meta.json may have none, or may write it before the deferred signal's next safe point and then say
    "interrupted"; it never says anything else."""
    last = (err.strip().splitlines() or [""])[-1]
    return [problem for problem, bad in [
        (f"exit {returncode}", returncode not in (130, 143)),
        (f"{took:.1f} s to exit", took > EXIT_WITHIN_S),
        ("a traceback", "Traceback" in err),
        (f"status {status}", status != "interrupted" and (had_meta or status is not None)),
        (f"last line {last!r}", f"interrupted by {sig.name}" not in last)] if bad]


def scenario_signals(work: Path, references: dict[str, Path], count: int, rng: random.Random) -> dict:
    result = new_result("signals")
    run_dir = work / "signals-pixel"
    for k in range(count):
        sig = signal.SIGTERM if k % 2 == 0 else signal.SIGINT
        if meta_of(run_dir).get("status") == "finished":
            break
        proc = launch(run_dir, "pixel")
        # early enough that the run outlives every signal: some land while it starts, most while it trains
        time.sleep(rng.uniform(1.0, STARTUP_S + SIGNAL_WINDOW_S))
        if proc.poll() is not None:
            continue
        had_meta = (run_dir / META_NAME).exists()
        proc.send_signal(sig)
        sent = time.time()
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        took = time.time() - sent
        result["injections"] += 1
        problems = signal_exit_problems(sig, proc.returncode, took, err, meta_of(run_dir).get("status"), had_meta)
        result.setdefault("exit_seconds", []).append(round(took, 2))
        if problems:
            result["failures"].append(f"{sig.name}: {', '.join(problems)}")
        reached, resumed_from = furthest_step(run_dir), checkpoint_step(run_dir)
        result["env_steps_lost"].append(reached - (resumed_from or 0))
    failed_signals = len(result["failures"])
    finish(run_dir, "pixel", references["pixel"], result)
    resumed_exactly = len(result["failures"]) == failed_signals
    result["passes"] = result["injections"] - failed_signals if resumed_exactly else 0
    return result


class SmallFilesystem:
    """A tmpfs mounted at `path` for a disk-full scenario (needs root), sized to 60% of what the uninterrupted
    `reference` run wrote, so it fills while the run writes; `grow()` gives it room for the whole run (4x), leaving
    the `with` unmounts it. `skipped` says why it could not be mounted (then nothing is mounted)."""

    def __init__(self, path: Path, reference: Path):
        self.path, self.skipped = path, None
        self.reference_bytes = sum(p.stat().st_size for p in reference.rglob("*") if p.is_file())
        self.size = int(self.reference_bytes * 0.6)

    def __enter__(self) -> SmallFilesystem:
        self.path.mkdir()
        got = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={self.size}", "tmpfs", str(self.path)],
                             capture_output=True, text=True)
        if got.returncode != 0:
            self.skipped = f"cannot mount a tmpfs here ({(got.stderr.strip().splitlines() or ['?'])[-1]})"
        return self

    def grow(self) -> None:
        subprocess.run(["mount", "-o", f"remount,size={self.reference_bytes * 4}", str(self.path)], check=True)

    def __exit__(self, *exc) -> None:
        if self.skipped is None:
            subprocess.run(["umount", "-l", str(self.path)], capture_output=True)


def scenario_disk_full(work: Path, references: dict[str, Path]) -> dict:
    result = new_result("disk_full")
    with SmallFilesystem(work / "small-fs", references["pixel"]) as small:
        if small.skipped:
            result["skipped"] = small.skipped
            return result
        run_dir = small.path / "run"
        result["injections"] = 1
        full = train_to_end(run_dir, "pixel")
        last = (full.stderr.strip().splitlines() or [""])[-1]
        resumed_from = checkpoint_step(run_dir)  # the previous checkpoint must load
        problems = [p for p, bad in [
            (f"exit {full.returncode}", full.returncode != RunOutOfSpace.exit_code),
            (f"last line {last!r}", "no space left" not in last or str(small.path) not in last),
            ("a traceback", "Traceback" in full.stderr),
            ("no loadable checkpoint", resumed_from is None)] if bad]
        result["tmpfs_bytes"], result["reference_run_bytes"] = small.size, small.reference_bytes
        result["message"] = last.replace(str(work), "<work>")
        result["env_steps_lost"].append(furthest_step(run_dir) - (resumed_from or 0))
        small.grow()
        before = len(result["failures"])
        finish(run_dir, "pixel", references["pixel"], result)
        if problems:
            result["failures"].append("; ".join(problems))
        result["passes"] = 1 if len(result["failures"]) == before and not problems else 0
    return result


def damage(path: Path, how: str) -> None:
    """Truncated to half, or one bit flipped in the middle of the file."""
    data = path.read_bytes()
    if how == "truncated":
        path.write_bytes(data[: len(data) // 2])
    else:
        i = len(data) // 2
        path.write_bytes(data[:i] + bytes([data[i] ^ 0x10]) + data[i + 1:])


DAMAGES = ("truncated", "bit-flipped")


def tally(result: dict, what: str, problems: list[str]) -> None:
    """One injection's outcome into `result`: a pass, or a failure naming what was damaged and the problems."""
    if problems:
        result["failures"].append(f"{what}: {'; '.join(problems)}")
    else:
        result["passes"] += 1


def stopped_pixel_run(run_dir: Path) -> Path:
    """A pixel run stopped at its first episode end, right after a checkpoint: every byte of it vouched for."""
    run_dir.mkdir()
    (run_dir / STOP_NAME).touch()
    stopped = train_to_end(run_dir, "pixel")
    if stopped.returncode != 3:
        raise RuntimeError(f"the run to damage did not stop as asked (exit {stopped.returncode})")
    return run_dir


def check_damaged_interrupted(work: Path, base: Path, result: dict) -> None:
    """Each of an interrupted run's latest.pt, eval.csv, meta.json and config.yaml damaged in a copy of `base`: the
    same command refuses in one line naming the file, and changes no file of the run."""
    targets = {"latest.pt": Path(CHECKPOINT_DIR) / CHECKPOINT_NAME, "eval.csv": Path(EVAL_NAME),
               "meta.json": Path(META_NAME), "config.yaml": Path(CONFIG_NAME)}
    for label, rel in targets.items():
        for how in DAMAGES:
            run_dir = work / f"damaged-{label}-{how}"
            shutil.copytree(base, run_dir)
            damage(run_dir / rel, how)
            before = digest(run_dir)
            got = train_to_end(run_dir, "pixel", timeout=300)
            result["injections"] += 1
            last = (got.stderr.strip().splitlines() or [""])[-1]
            tally(result, f"{label} {how}", [p for p, bad in [
                (f"exit {got.returncode}", got.returncode != 2),
                (f"the message does not name {label}: {last!r}", label not in last),
                ("a file of the run changed", digest(run_dir) != before)] if bad])
            shutil.rmtree(run_dir, ignore_errors=True)


def check_undamaged_lands(work: Path, reference: Path, result: dict) -> None:
    """The control: undamaged, the finished `reference` lands as the records its meta.json vouches for (the table's
    check passes)."""
    from sweeps.operations.landing import land, portable_records

    landed = work / "landed"
    land(landed, portable_records(reference, "results/runs/x"))
    result["injections"] += 1
    try:
        check_finished_digests(landed, read_meta(landed / META_NAME))
        result["passes"] += 1
    except ValueError as err:
        result["failures"].append(f"undamaged: the landed records differ from their digests: {err}")
    shutil.rmtree(landed, ignore_errors=True)


def check_damaged_finished(work: Path, reference: Path, result: dict) -> None:
    """A finished run's eval.csv and train.csv damaged in a copy of `reference`, as `make table` and the campaign's
    harvest read them: the table skips the run naming the file, the harvest refuses it naming the file."""
    from analysis.runs import load_runs
    from sweeps.operations.landing import portable_records

    for label in (EVAL_NAME, TRAIN_NAME):
        for how in DAMAGES:
            root = work / f"finished-{label}-{how}"
            run_dir = root / "cartpole_swingup" / "rad" / "4k" / "seed1"
            shutil.copytree(reference, run_dir)
            damage(run_dir / label, how)
            result["injections"] += 1
            skipped = [s.reason for s in load_runs([root]).skipped]
            try:
                portable_records(run_dir, "results/runs/x")
                harvest = "harvested"
            except ValueError as err:
                harvest = str(err)
            tally(result, f"finished {label} {how}", [p for p, bad in [
                (f"make table: {skipped}", not any(r.startswith(label) for r in skipped)),
                (f"the harvest: {harvest}", not harvest.startswith(label))] if bad])
            shutil.rmtree(root, ignore_errors=True)


def scenario_damaged(work: Path, references: dict[str, Path]) -> dict:
    result = new_result("damaged")
    base = stopped_pixel_run(work / "damaged-base")
    check_damaged_interrupted(work, base, result)
    check_undamaged_lands(work, references["pixel"], result)
    check_damaged_finished(work, references["pixel"], result)
    return result


def scenario_nonfinite(work: Path) -> dict:
    result = new_result("nonfinite")
    run_dir = work / "nonfinite-pixel"
    env = {**os.environ, FAILPOINT_ENV: "replay.reward@150"}
    got = subprocess.run(command(run_dir, "pixel"), cwd=PROJECT_ROOT, capture_output=True, text=True, env=env,
                         timeout=900)
    result["injections"] = 1
    meta = meta_of(run_dir)
    failure = meta.get("failure") or {}
    last = (got.stderr.strip().splitlines() or [""])[-1]
    problems = [p for p, bad in [
        (f"exit {got.returncode}", got.returncode != 1),
        (f"status {meta.get('status')}", meta.get("status") != "failed"),
        (f"failure names {failure.get('loss')!r}", failure.get("loss") != "critic_loss"),
        ("no update named", not failure.get("update")),
        ("no loadable last good checkpoint", checkpoint_step(run_dir) != failure.get("last_good_checkpoint_env_step")),
        ("a traceback", "Traceback" in got.stderr)] if bad]
    result["message"] = last.replace(str(work), "<work>")
    if problems:
        result["failures"].append("; ".join(problems))
    else:
        result["passes"] = 1
    return result


def wait_for(condition, timeout: float, proc: subprocess.Popen | None = None) -> bool:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return True
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.25)
    return False


def study_command(study_dir: Path, name: str, trials: int, storage: str | None, budget: int | None = None) -> list[str]:
    """The tuner's command for a soak study: CCFDM's smoke search (its budget unless `budget`), no pruner; on `storage`
    (a database URL) with a heartbeat short enough that a dead worker's trial is failed within the scenario, else
    the journal file."""
    budget_args = ["--budget", str(budget)] if budget else []
    cmd = [sys.executable, "-m", "sweeps.tune", "--agent", "ccfdm", "--smoke", *budget_args, "--trials", str(trials),
           "--pruner", "none", "--study-dir", str(study_dir), "--study-name", name]
    if storage:
        cmd += ["--storage", storage, "--heartbeat", "2", "--grace-period", "6"]
    return cmd


def scenario_study(work: Path, rng: random.Random, storage: str | None = None) -> dict:
    """An Optuna worker killed with SIGKILL mid-trial; the same command finishes the study."""
    import optuna

    result = new_result("study_postgresql" if storage else "study_journal")
    study_dir = work / ("study-pg" if storage else "study")
    trials, name = 3, f"soak-{int(time.time())}"  # a shared database may hold the studies of earlier soaks
    cmd = study_command(study_dir, name, trials, storage)
    proc = subprocess.Popen(cmd, cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    victim = study_dir / "trials" / "0001" / "seed1"
    if not wait_for(lambda: (victim / EVAL_NAME).exists(), 600, proc):
        proc.kill()
        result["failures"].append(f"the study never reached trial 1 (exit {proc.wait()})")
        return result
    time.sleep(rng.uniform(0.5, 4.0))
    reached = furthest_step(victim)
    proc.kill()
    proc.wait()
    result["injections"] = 1
    result["env_steps_lost"].append(max(reached, furthest_step(victim)) - (checkpoint_step(victim) or 0))
    if storage:
        time.sleep(8)  # past the grace period: the dead worker's trial has no heartbeat
    again = subprocess.run(cmd, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=900)
    if again.returncode != 0:
        result["failures"].append(f"the same command exited {again.returncode}: "
                                  f"{(again.stderr.strip().splitlines() or ['?'])[-1]}")
        return result
    if storage:
        backend = optuna.storages.RDBStorage(storage)
    else:
        from optuna.storages import JournalStorage
        from optuna.storages.journal import JournalFileBackend

        backend = JournalStorage(JournalFileBackend(str(study_dir / "journal.log")))
    study = optuna.load_study(study_name=name, storage=backend)
    states = [t.state.name for t in study.trials]
    complete = [t for t in study.trials if t.state.name == "COMPLETE"]
    killed = study.trials[1]
    retries = [t for t in study.trials if t.user_attrs.get("retry_of") == 1]
    meta = meta_of(victim)
    problems = [p for p, bad in [
        (f"states {states}", len(complete) != trials),
        (f"the killed trial is {killed.state.name}", killed.state.name != "FAIL"),
        (f"{len(retries)} retries of it", len(retries) != 1),
        ("the retry has other parameters", bool(retries) and retries[0].params != killed.params),
        ("the retry did not resume the killed trial's run", meta.get("resumed_at_env_step") is None),
        ("a trial number twice", len({t.number for t in study.trials}) != len(study.trials))] if bad]
    result["trial_states"] = states
    if problems:
        result["failures"].append("; ".join(problems))
    else:
        result["passes"] = 1
    return result


def scenario_postgres_restart(work: Path, storage: str, restart: str) -> dict:
    """PostgreSQL restarted (`restart`, a shell command) under a running study: its worker goes on or exits with one
    line, and the same command then finishes the study without counting a trial twice."""
    import optuna

    result = new_result("postgres_restart")
    study_dir = work / "study-pg-restart"
    trials, name = 3, f"soak-restart-{int(time.time())}"
    cmd = study_command(study_dir, name, trials, storage, RESTART_TRIAL_BUDGET)
    proc = subprocess.Popen(cmd, cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if not wait_for(lambda: (study_dir / "trials" / "0001" / "seed1" / EVAL_NAME).exists(), 600, proc):
        proc.kill()
        result["failures"].append(f"the study never reached trial 1 (exit {proc.wait()})")
        return result
    # no pipes: the restarted server would hold them open
    restarted = subprocess.run(restart, shell=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               timeout=120)
    result["injections"] = 1
    if restarted.returncode != 0:
        proc.kill()
        result["failures"].append(f"the restart command exited {restarted.returncode}")
        return result
    try:
        _, err = proc.communicate(timeout=900)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    result["first_worker"] = {"exit": proc.returncode, "last_line": (err.strip().splitlines() or [""])[-1][-300:]}
    time.sleep(8)  # past the grace period, for a trial the first worker left running
    again = subprocess.run(cmd, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=900)
    study = optuna.load_study(study_name=name, storage=optuna.storages.RDBStorage(storage))
    states = [t.state.name for t in study.trials]
    result["trial_states"] = states
    problems = [p for p, bad in [
        ("the first worker printed a traceback", "Traceback" in err),
        (f"the same command exited {again.returncode}", again.returncode != 0),
        (f"states {states}", states.count("COMPLETE") != trials),
        ("a trial number twice", len({t.number for t in study.trials}) != len(study.trials))] if bad]
    if problems:
        result["failures"].append("; ".join(problems))
    else:
        result["passes"] = 1
    return result


def campaign_command(store: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "sweeps.operations.campaign", *args, "--store", str(store)]


def scenario_campaign(work: Path, rng: random.Random) -> dict:
    """The campaign's worker (and its run) killed with SIGKILL while it holds the store's lock; the next start
    says what it found and the run resumes from its checkpoint."""
    result = new_result("campaign")
    store = work / "campaign-store"
    start = campaign_command(store, "start", "--methods", "sac_pixel", "--seeds", "1", "--budget", "4000",
                             "--override", "profile=tiny", "--override", "train.tensorboard=false")
    run_dir = store / "runs" / "cartpole_swingup" / "sac_pixel" / "4k" / "seed1"
    got = subprocess.run(start, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300)
    if got.returncode != 0 or not wait_for(lambda: checkpoint_step(run_dir) not in (None, 0), 600):
        result["failures"].append(f"the campaign did not train (exit {got.returncode}: {got.stdout.strip()[-200:]})")
        return result
    holder = lock_holder(store / "campaign.lock")
    time.sleep(rng.uniform(0.5, 3.0))
    reached_at_kill = furthest_step(run_dir)
    os.killpg(holder, signal.SIGKILL)  # the worker's session: the worker and its run, as a lost machine
    wait_for(lambda: not pid_alive(holder), 30)
    result["injections"] = 1
    resumed_from = checkpoint_step(run_dir)
    result["env_steps_lost"].append(max(reached_at_kill, furthest_step(run_dir)) - (resumed_from or 0))
    again = subprocess.run(start, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300)
    found = [line for line in again.stdout.splitlines() if line.startswith("campaign: found")]
    resumed = wait_for(lambda: resumed_at(run_dir, resumed_from), 300)
    stopped = subprocess.run(campaign_command(store, "stop", "--timeout", "300"), cwd=PROJECT_ROOT,
                             capture_output=True, text=True, timeout=400)
    meta = meta_of(run_dir)
    problems = [p for p, bad in [
        (f"the second start exited {again.returncode}", again.returncode != 0),
        ("it did not say what it found", not any("left running by a lost process" in f for f in found)),
        ("the run did not resume from its checkpoint", not resumed),
        (f"stop exited {stopped.returncode}", stopped.returncode != 0),
        ("its meta.json records no second segment", len(meta.get("segments") or []) < 2)] if bad]
    result["message"] = (found or [""])[0].replace(str(work), "<work>")
    if problems:
        result["failures"].append("; ".join(problems))
    else:
        result["passes"] = 1
    return result


def scenario_campaign_disk_full(work: Path, references: dict[str, Path]) -> dict:
    """The campaign's store on a tmpfs that fills: the worker stops the queue (one line in its log), the run keeps
    its previous checkpoint, and after the tmpfs grows the next start resumes it."""
    result = new_result("campaign_disk_full")
    with SmallFilesystem(work / "small-store", references["pixel"]) as small:
        if small.skipped:
            result["skipped"] = small.skipped
            return result
        store = small.path / "store"
        start = campaign_command(store, "start", "--methods", "rad", "--seeds", "1", "--budget", "4000",
                                 "--override", "profile=tiny", "--override", "train.tensorboard=false")
        run_dir = store / "runs" / "cartpole_swingup" / "rad" / "4k" / "seed1"
        subprocess.run(start, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300)
        result["injections"] = 1
        began = wait_for(lambda: (run_dir / META_NAME).exists(), 300)
        worker_done = began and wait_for(lambda: not lock_holder_pid(store / "campaign.lock"), 900)
        log = (store / "campaign.log").read_text(errors="replace") if (store / "campaign.log").exists() else ""
        meta = meta_of(run_dir)
        resumed_from = checkpoint_step(run_dir)
        result["env_steps_lost"].append(furthest_step(run_dir) - (resumed_from or 0))
        small.grow()
        again = subprocess.run(start, cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=300)
        resumed = wait_for(lambda: resumed_at(run_dir, resumed_from), 300)
        subprocess.run(campaign_command(store, "stop", "--timeout", "300"), cwd=PROJECT_ROOT, capture_output=True,
                       text=True, timeout=400)
        problems = [p for p, bad in [
            ("the worker did not stop", not worker_done),
            ("its log does not say the store is full", "no space left" not in log),
            (f"the run's status is {meta.get('status')}", meta.get("status") != "interrupted"),
            ("no loadable checkpoint", resumed_from is None),
            ("the next start did not say what it found", "campaign: found" not in again.stdout),
            ("the run did not resume from its checkpoint", not resumed),
        ] if bad]
        result["message"] = next((line for line in log.splitlines() if "no space left" in line), "")
        result["message"] = result["message"].replace(str(work), "<work>")
        if problems:
            result["failures"].append("; ".join(problems))
        else:
            result["passes"] = 1
    return result


def resumed_at(run_dir: Path, env_step: int | None) -> bool:
    """Whether a new launch of the run resumed from the checkpoint at `env_step` (and trains or has finished)."""
    meta = meta_of(run_dir)
    return env_step is not None and meta.get("resumed_at_env_step") == env_step and \
        meta.get("status") in ("running", "finished")


def lock_holder(path: Path) -> int:
    pid = lock_holder_pid(path)
    if pid is None:
        raise RuntimeError(f"{path}: no live holder")
    return pid


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


# ---- the soak --------------------------------------------------------------------------------------------
# name: (the reference runs it compares with, how it runs); `needs` says which uninterrupted runs are trained first
SCENARIOS = {
    "kill9": (("pixel", "state"), lambda o: scenario_kill9(o.work, o.references, o.kills, o.rng)),
    "signals": (("pixel",), lambda o: scenario_signals(o.work, o.references, o.signals, o.rng)),
    "disk_full": (("pixel",), lambda o: scenario_disk_full(o.work, o.references)),
    "damaged": (("pixel",), lambda o: scenario_damaged(o.work, o.references)),
    "nonfinite": ((), lambda o: scenario_nonfinite(o.work)),
    "study_journal": ((), lambda o: scenario_study(o.work, o.rng)),
    "study_postgresql": ((), lambda o: scenario_study(o.work, o.rng, o.postgres)),
    "postgres_restart": ((), lambda o: scenario_postgres_restart(o.work, o.postgres, o.postgres_restart)),
    "campaign": ((), lambda o: scenario_campaign(o.work, o.rng)),
    "campaign_disk_full": (("pixel",), lambda o: scenario_campaign_disk_full(o.work, o.references)),
}


def chosen_scenarios(only: list[str] | None, postgres: str | None, postgres_restart: str | None) -> list[str]:
    """The scenarios a soak runs, in their order: `only` (all by default); the PostgreSQL ones only with a server."""
    names = [n for n in SCENARIOS if only is None or n in only]
    return [n for n in names if (n != "study_postgresql" or postgres) and
            (n != "postgres_restart" or (postgres and postgres_restart))]


def reference_run(references: Path, kind: str) -> tuple[Path, float]:
    """The uninterrupted run of `kind` in `references` and the seconds it took: trained there first unless a
    finished one is there already (with the seconds it took, reference-<kind>.json)."""
    ref, took = references / f"reference-{kind}", references / f"reference-{kind}.json"
    if took.exists() and meta_of(ref).get("status") == "finished":
        return ref, float(json.loads(took.read_text())["seconds"])
    shutil.rmtree(ref, ignore_errors=True)  # a run left half-trained
    t = time.time()
    done = train_to_end(ref, kind)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["?"])[-1]
        raise RuntimeError(f"the uninterrupted {kind} run failed: {last}")
    seconds = time.time() - t
    atomic_write_text(took, json.dumps({"seconds": seconds}) + "\n")
    return ref, seconds


def soak(kills: int, signals: int, seed: int, work: Path, postgres: str | None = None,
         postgres_restart: str | None = None, only: list[str] | None = None, references: Path | None = None) -> dict:
    """The chosen scenarios (`only`, else all) in their order; each draws its moments from a generator of its own
    (the seed and its name), so that a scenario injects at the same moments whichever others run with it. The
    uninterrupted runs they compare with are trained in `references` (default `work`), or read from it."""
    provenance = {"date": now_iso(), **git_state(), "host": platform.node(), "cpu_platform": cpu_platform()}
    names = chosen_scenarios(only, postgres, postgres_restart)
    kinds = [k for k in AGENTS if any(k in SCENARIOS[n][0] for n in names)]
    refs: dict = {}
    for kind in kinds:
        refs[kind], refs[kind + "_seconds"] = reference_run(references or work, kind)
    scenarios = []
    for name in names:
        state = SimpleNamespace(work=work, references=refs, kills=kills, signals=signals, postgres=postgres,
                     postgres_restart=postgres_restart, rng=random.Random(f"{seed}:{name}"))
        t = time.time()
        try:
            result = SCENARIOS[name][1](state)
        except Exception as exc:  # a scenario that breaks is a failure of the soak, recorded, not a crash
            result = new_result(name)
            result["failures"].append(f"the scenario itself raised {type(exc).__name__}: {exc}")
        result["seconds"] = round(time.time() - t, 1)
        scenarios.append(result)
        print(summary_line(result), flush=True)
    return {**provenance, "seed": seed, "runs": {k: " ".join(run_overrides(k)) for k in kinds},
            "reference_seconds": {k: round(refs[k + "_seconds"], 1) for k in kinds},
            "versions": library_versions(), "scenarios": scenarios,
            "passed": all(not s["failures"] for s in scenarios)}


def summary_line(s: dict) -> str:
    if s.get("skipped"):
        return f"{s['scenario']:<18} skipped: {s['skipped']}"
    lost = s["env_steps_lost"]
    lost_text = f", env steps lost per injection {min(lost)}-{max(lost)}" if lost else ""
    line = (f"{s['scenario']:<18} {s['passes']}/{s['injections']} passed{lost_text} ({s['seconds']:.0f} s)")
    return line + "".join(f"\n{'':19}FAILED {f}" for f in s["failures"])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kills", type=int, default=20, help="SIGKILLs across the pixel and the state run (default 20)")
    p.add_argument("--signals", type=int, default=6, help="SIGTERMs and SIGINTs, alternating (default 6)")
    p.add_argument("--seed", type=int, default=0, help="the seed of the injection moments")
    p.add_argument("--out", type=Path, default=SOAK_DIR, help="where soak-<date>.json goes (default results/soak)")
    p.add_argument("--work", type=Path, default=None, help="scratch for the runs (default: a temp dir, deleted)")
    p.add_argument("--only", default=None, metavar="NAME,...",
                   help=f"only these scenarios, in the soak's order (of: {', '.join(SCENARIOS)})")
    p.add_argument("--references", type=Path, default=None, metavar="DIR",
                   help="where the uninterrupted runs are trained, or read from if they finished there already "
                        "(default: in the scratch folder)")
    p.add_argument("--postgres", default=None, metavar="URL",
                   help="also kill a study's worker on this PostgreSQL database (postgresql://...; left out without)")
    p.add_argument("--postgres-restart", default=None, metavar="COMMAND",
                   help="with --postgres: a shell command that restarts that server, run under a running study")
    args = p.parse_args(argv)
    for field, value in (("--kills", args.kills), ("--signals", args.signals)):
        if value < 1:
            print(f"error: {field}: must be >= 1, got {value}", file=sys.stderr)
            return 2
    only = None if args.only is None else [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in only or [] if n not in SCENARIOS]
    if only is not None and (unknown or not only):
        print(f"error: --only: {'unknown scenario ' + ', '.join(unknown) if unknown else 'no scenario named'} "
              f"(of: {', '.join(SCENARIOS)})", file=sys.stderr)
        return 2
    unserved = [n for n in only or [] if n not in chosen_scenarios([n], args.postgres, args.postgres_restart)]
    if unserved:
        print(f"error: --only: {', '.join(unserved)} needs --postgres (and postgres_restart --postgres-restart)",
              file=sys.stderr)
        return 2
    work = Path(args.work or tempfile.mkdtemp(prefix="ccfdm-soak-")).resolve()
    if any(work.iterdir()) if work.exists() else False:
        print(f"error: --work: {work} is not empty", file=sys.stderr)
        return 2
    work.mkdir(parents=True, exist_ok=True)
    if args.references is not None:
        args.references.mkdir(parents=True, exist_ok=True)
    report = soak(args.kills, args.signals, args.seed, work, args.postgres, args.postgres_restart, only,
                  args.references and args.references.resolve())
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"soak-{time.strftime('%Y%m%d-%H%M%S')}.json"
    atomic_write_text(path, json.dumps(report, indent=1) + "\n")
    print(f"{'passed' if report['passed'] else 'FAILED'}: {path}")
    if args.work is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if report["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())

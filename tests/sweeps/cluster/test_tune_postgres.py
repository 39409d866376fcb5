"""One Optuna study on a real PostgreSQL server, shared by two worker processes started apart (as two
machines would): no trial runs twice, a worker killed mid-trial has its trial retried by the other
through the heartbeat (resuming its run from the checkpoint), and best.json / trials.csv agree with the
database; a server restart, or a connection the server ends mid-query, costs no trial; workers that open an
empty database at once all get the storage."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest

from sweeps.tune import rdb_url

TRIALS, BUDGET = 2, 2000  # smoke runs: evaluations and checkpoints every 1000 env steps
# Hang guards, not budgets: the tests act on the trials' progress (a checkpoint, an evaluation), and these only end
# a test that makes none. They allow for a loaded machine: beside other test sessions on 2 cores (load 15) a smoke
# trial's evaluation at env step 0 took 46 s and its first 1000 env steps more than 300 s.
FIRST_CHECKPOINT_S, STUDY_S = 1200, 1800


def tune_command(url: str, study_dir: Path, worker_id: int) -> list[str]:
    """`make tune STORAGE=<url> SMOKE=1 ...` as each machine would run it (docs/sweeps.md shows the same)."""
    return [sys.executable, "-m", "sweeps.tune", "--smoke", "--trials", str(TRIALS), "--budget", str(BUDGET),
            "--pruner", "none", "--storage", url, "--study-dir", str(study_dir), "--study-name", "shared",
            "--worker-id", str(worker_id), "--heartbeat", "1", "--grace-period", "5"]


def start(cmd: list[str], log: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, env=env, start_new_session=True)


def wait_for(predicate, what: str, timeout: float):
    deadline = time.time() + timeout
    while time.time() < deadline:
        got = predicate()
        if got is not None:
            return got
        time.sleep(0.5)
    raise AssertionError(f"timed out waiting for {what}")


def test_two_workers_share_a_study_and_a_killed_workers_trial_is_retried(postgres, tmp_path):
    study_dir = tmp_path / "study"
    logs = [tmp_path / "worker0.log", tmp_path / "worker1.log"]
    doomed = start(tune_command(postgres.url, study_dir, 0), logs[0])
    survivor = start(tune_command(postgres.url, study_dir, 1), logs[1])  # at the same time, on an empty database

    # Kill worker 0 once its trial has an evaluation and a checkpoint at 1000 env steps (a run also checkpoints
    # at its start: meta.json's segment, updated after each checkpoint, says which one is on disk).
    def checkpointed_trial():
        for line in logs[0].read_text().splitlines():
            if line.startswith("[tune] trial ") and " seed 1 env step 1000:" in line:
                number = int(line.split()[2])  # a first attempt: its trial dir is named by its number
                meta = study_dir / f"trials/{number:04d}/seed1/meta.json"
                checkpointed_at = json.loads(meta.read_text())["segments"][-1]["env_steps"][1]
                return number if checkpointed_at >= 1000 else None
        return None

    try:
        killed_number = wait_for(checkpointed_trial, "worker 0's first checkpoint", timeout=FIRST_CHECKPOINT_S)
        os.killpg(doomed.pid, signal.SIGKILL)
        doomed.wait()
        assert survivor.wait(timeout=STUDY_S) == 0, logs[1].read_text()[-3000:]
    finally:
        for worker in (doomed, survivor):
            if worker.poll() is None:
                os.killpg(worker.pid, signal.SIGKILL)
                worker.wait()
    study = optuna.load_study(study_name="shared", storage=rdb_url(postgres.url))
    trials = study.get_trials()
    killed = trials[killed_number]
    assert killed.state.name == "FAIL"
    complete = [t for t in trials if t.state.name == "COMPLETE"]
    assert len(complete) == TRIALS
    # no trial ran twice: each finished trial has its own run dir and its own parameters
    dirs = [t.user_attrs["run_dir"] for t in complete]
    assert len(set(dirs)) == TRIALS and len({tuple(sorted(t.params.items())) for t in complete}) == TRIALS
    # the killed trial was retried with its parameters in its run dir, resuming from the checkpoint
    (retry,) = [t for t in complete if t.user_attrs["run_dir"] == killed.user_attrs["run_dir"]]
    assert retry.number > killed.number and retry.params == killed.params
    run_dir = Path(killed.user_attrs["run_dir"]) / "seed1"
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and len(meta["segments"]) == 2
    assert meta["segments"][1]["env_steps"][0] == 1000
    with open(run_dir / "eval.csv") as f:
        assert [int(r["env_step"]) for r in csv.DictReader(f)] == [0, 1000, 2000]

    # the summary files say what the database says
    with open(study_dir / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(int(r["number"]), r["state"]) for r in rows] == [(t.number, t.state.name) for t in trials]
    for r, t in zip(rows, trials):
        assert (r["value"] == "" and t.value is None) or float(r["value"]) == t.value
    best = json.loads((study_dir / "best.json").read_text())["best"]
    assert best["number"] == study.best_trial.number and best["value"] == study.best_value
    assert "ccfdm-test" not in (study_dir / "study.json").read_text()  # the password is not recorded


def test_a_server_restart_under_a_running_study_costs_no_trial_and_prints_no_traceback(postgres, tmp_path):
    from tests.sweeps.cluster.cluster_services import _as_server_user, postgres_bin

    study_dir, log = tmp_path / "study", tmp_path / "worker.log"
    cmd = tune_command(postgres.url, study_dir, 0) + ["--study-name", "restarted"]  # the last one counts
    worker = start(cmd, log)
    try:
        wait_for(lambda: True if "env step 1000:" in log.read_text() else None, "a trial's first evaluation",
                 FIRST_CHECKPOINT_S)
        restarted = _as_server_user([str(postgres_bin() / "pg_ctl"), "-D", str(postgres.data), "-l",
                                     str(postgres.data.parent / "postgres.log"), "-w", "-m", "fast", "restart"],
                                    timeout=120, stdin=subprocess.DEVNULL)
        assert restarted.returncode == 0, restarted.stderr
        assert worker.wait(timeout=STUDY_S) == 0
    finally:
        if worker.poll() is None:
            os.killpg(worker.pid, signal.SIGKILL)
            worker.wait()
    assert "Traceback" not in log.read_text(), "the pooled connections the restart dropped are replaced (pre-ping)"
    study = optuna.load_study(study_name="restarted", storage=rdb_url(postgres.url))
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * TRIALS


@pytest.mark.filterwarnings("ignore:Heartbeat of storage")  # a call made by hand, not by optimize
def test_a_heartbeat_whose_connection_the_server_ends_mid_query_is_made_again_on_a_new_one(postgres, tmp_path, capsys):
    """The race a restart can land in, made certain: pool_pre_ping has passed the connection, and the server ends
    it (pg_terminate_backend) as the heartbeat's query is sent."""
    import sqlalchemy
    from sqlalchemy import event

    from sweeps.tune import open_storage

    storage = open_storage(postgres.url, tmp_path, heartbeat=1.0, grace_period=5.0)
    study = optuna.create_study(storage=storage, study_name="terminated")
    trial_id = study.ask()._trial_id
    admin = sqlalchemy.create_engine(rdb_url(postgres.url))
    ended = []

    @event.listens_for(storage.engine, "before_cursor_execute")
    def end_this_connection(conn, cursor, statement, parameters, context, executemany):
        if "trial_heartbeats" in statement and not ended:
            pid = conn.connection.dbapi_connection.info.backend_pid
            with admin.connect() as other:  # waits up to 10 s for the backend to be gone
                assert other.execute(sqlalchemy.text("SELECT pg_terminate_backend(:pid, 10000)"), {"pid": pid}).scalar()
            ended.append(pid)

    try:
        storage.record_heartbeat(trial_id)
        assert ended, "the heartbeat's connection was ended under it"
        with admin.connect() as other:
            recorded = other.execute(sqlalchemy.text("SELECT count(*) FROM trial_heartbeats WHERE trial_id = :t"),
                                     {"t": trial_id})
            assert recorded.scalar() == 1, "the heartbeat is recorded, on a new connection"
    finally:
        admin.dispose()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dropped a connection during record_heartbeat" in err[0], err




def open_storages_racing_for(url: str, contested: str, workers: int, tmp_path: Path):
    """`workers` threads open the storage at once, and the race for the `contested` table or type is made certain:
    every worker first reaches its CREATE of it (having seen it absent), then one goes on and the others send theirs
    only once the winner has committed it, as the losers of a real race do. Returns the storages, the errors, and
    how many CREATEs were lost."""
    import threading

    import sqlalchemy
    from sqlalchemy import event

    from sweeps.tune import open_storage

    admin = sqlalchemy.create_engine(rdb_url(url))
    arrived, lost, changed = [], [], threading.Condition()

    def committed() -> bool:
        with admin.connect() as conn:  # the schema is the URL's search_path
            found = conn.execute(sqlalchemy.text("SELECT to_regclass(:n)::text, to_regtype(:n)::text"),
                                 {"n": contested}).one()
            return any(found)

    def create_after_the_winner(conn, cursor, statement, parameters, context, executemany):
        words = statement.split()
        if words[:1] != ["CREATE"] or words[1:2] not in (["TABLE"], ["TYPE"]) or words[2] != contested:
            return
        with changed:
            arrived.append(threading.get_ident())
            changed.notify_all()
            changed.wait_for(lambda: len(arrived) >= workers, timeout=60)
        if arrived[0] != threading.get_ident():
            deadline = time.time() + 60
            while not committed() and time.time() < deadline:
                time.sleep(0.05)
            lost.append(contested)

    barrier, errors, opened = threading.Barrier(workers), [], []

    def open_at_once():
        barrier.wait()
        try:
            opened.append(open_storage(url, tmp_path))
        except ValueError as err:
            errors.append(str(err))

    event.listen(sqlalchemy.engine.Engine, "before_cursor_execute", create_after_the_winner)
    try:
        threads = [threading.Thread(target=open_at_once) for _ in range(workers)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=300)
    finally:
        event.remove(sqlalchemy.engine.Engine, "before_cursor_execute", create_after_the_winner)
        admin.dispose()
    return opened, errors, len(lost)


@pytest.mark.parametrize("contested", ["studydirection", "alembic_version"])
def test_workers_opening_a_new_database_at_once_all_get_the_storage(postgres, tmp_path, contested):
    """Workers started together race to create the tables: Optuna's (its first CREATE is an enum type) on an empty
    database, alembic's where Optuna's tables are there without its stamp. A loser's CREATE ends with
    duplicate_object or duplicate_table; it opens what the winner made."""
    import sqlalchemy

    workers, schema = 4, f"new_{contested}"
    admin = sqlalchemy.create_engine(rdb_url(postgres.url))
    url = f"{postgres.url}?options=-csearch_path%3D{schema}"
    try:
        with admin.begin() as conn:
            conn.execute(sqlalchemy.text(f"CREATE SCHEMA {schema}"))
        if contested == "alembic_version":
            optuna.storages.RDBStorage(rdb_url(url)).engine.dispose()
            with admin.begin() as conn:
                conn.execute(sqlalchemy.text(f"DROP TABLE {schema}.alembic_version"))
        opened, errors, lost = open_storages_racing_for(url, contested, workers, tmp_path)
        try:
            assert lost == workers - 1, f"{lost} of {workers - 1} losing CREATEs were sent"
            assert not errors, errors
            assert len(opened) == workers
        finally:
            for storage in opened:
                storage.engine.dispose()
        with admin.connect() as conn:  # one schema version row, one alembic stamp
            assert conn.execute(sqlalchemy.text(f"SELECT count(*) FROM {schema}.version_info")).scalar() == 1
            assert conn.execute(sqlalchemy.text(f"SELECT count(*) FROM {schema}.alembic_version")).scalar() == 1
    finally:
        admin.dispose()

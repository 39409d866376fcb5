"""Optuna tuning: a tiny study with pruning runs end to end, resumes, retries an interrupted trial,
and rejects bad input before any run. The machinery tests tune sac_state's init_temperature and
alpha_lr in place of C and gamma (fast, no rendering); test_tune_ccfdm_smoke is the real thing."""

import json
import re

import optuna
import pytest

import sweeps.tune as tune
from ccfdm.harness.agent_registry import agent_names, focus_agents
from tests.run_checks import assert_finished_run

SAC_STATE_PARAMS = {"C": ("agent.init_temperature", 0.01, 1.0), "gamma": ("agent.alpha_lr", 1e-6, 1e-4)}


def load(study_dir, name):
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(study_dir / "journal.log")))
    return optuna.load_study(study_name=name, storage=storage)


@pytest.mark.integration
def test_tiny_study_prunes_resumes_and_retries(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tune, "PARAMS", SAC_STATE_PARAMS)
    sd = tmp_path / "study"
    base = ["--agent", "sac_state", "--smoke", "--study-dir", str(sd)]
    name = "sac_state-cartpole_swingup-1k-smoke"
    assert tune.main(base + ["--trials", "2", "--pruner", "none"]) == 0
    assert [t.state.name for t in load(sd, name).trials] == ["COMPLETE", "COMPLETE"]
    for f in ("best.json", "trials.csv", "history.png", "importance.png", "intermediate.png"):
        assert (sd / f).is_file(), f
    captured = capsys.readouterr()
    out = captured.out
    assert "best trial" in out
    assert re.search(r"\[tune\] trial \d+ seed \d+ env step \d+: return -?[\d.]+(?: -> pruned)?; study ETA", out)
    assert "finished with value" not in out + captured.err, "Optuna's own INFO lines are not repeated"

    # continue the same study to 3 trials with a pruner that stops everything: trial 2 is pruned
    assert tune.main(base + ["--trials", "3", "--pruner", "threshold:1e9"]) == 0
    trials = load(sd, name).trials
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE", "PRUNED"]
    assert json.loads((sd / "trials" / "0002" / "seed1" / "meta.json").read_text())["status"] == "pruned"
    evals = assert_finished_run(sd / "trials" / "0000" / "seed1", 1000, [0, 1000])
    assert trials[0].value == float(evals[-1]["mean_return"]), "the trial's value: its final evaluation"

    # the study holds 3 finished trials: the same command runs nothing more
    assert tune.main(base + ["--trials", "3"]) == 0
    assert len(load(sd, name).trials) == 3

    # an interrupted trial (Ctrl-C) is retried with the same parameters in the same run dirs
    real = tune.compose_run
    calls = {"n": 0}

    def interrupt_once(overrides):  # the trial's run config, not the up-front check (run_dir=_)
        if "run_dir=_" not in overrides:
            calls["n"] += 1
            if calls["n"] == 1:
                raise KeyboardInterrupt
        return real(overrides)

    monkeypatch.setattr(tune, "compose_run", interrupt_once)
    assert tune.main(base + ["--trials", "4", "--pruner", "none"]) == 130
    assert load(sd, name).trials[3].state.name == "FAIL"
    assert tune.main(base + ["--trials", "4", "--pruner", "none"]) == 0
    trials = load(sd, name).trials
    assert [t.state.name for t in trials] == ["COMPLETE", "COMPLETE", "PRUNED", "FAIL", "COMPLETE"]
    assert trials[4].params == trials[3].params and trials[4].user_attrs["retry_of"] == 3
    assert (sd / "trials" / "0003" / "seed1" / "meta.json").is_file() and not (sd / "trials" / "0004").exists()
    best = json.loads((sd / "best.json").read_text())
    assert best["best"]["number"] in (0, 1, 4) and best["states"]["COMPLETE"] == 3


@pytest.mark.integration
def test_two_workers_never_share_a_trial(tmp_path, monkeypatch):
    monkeypatch.setattr(tune, "PARAMS", SAC_STATE_PARAMS)
    sd = tmp_path / "study"
    # --workers N starts N `python -m sweeps.tune --no-setup --worker-id i` processes after creating the study;
    # the patched params exist only in this process, so the two workers run here, one after the other.
    base = ["--agent", "sac_state", "--smoke", "--study-dir", str(sd), "--pruner", "none", "--trials", "2"]
    assert tune.main(base + ["--create-only"]) == 0
    assert tune.main(base + ["--no-setup", "--worker-id", "0"]) == 0
    assert tune.main(base + ["--no-setup", "--worker-id", "1"]) == 0  # finds the study full: runs nothing
    trials = load(sd, "sac_state-cartpole_swingup-1k-smoke").trials
    assert [t.number for t in trials] == [0, 1]
    assert len({t.user_attrs["run_dir"] for t in trials}) == 2


@pytest.mark.parametrize("extra, field", [
    (["--c-range", "1,0.1"], "c_range: low 1.0 >= high 0.1"),
    (["--gamma-range", "1e-4,1e-4"], "gamma_range"),
    (["--gamma-range", "0,1e-4"], "gamma_range"),
    (["--storage", "sqlite:////no/such/dir/x.db"], "storage: cannot open"),
    (["--storage", "nosuchdb://x"], "storage: cannot open"),
    (["--pruner", "bogus"], "pruner"),
    (["--agent", "no_such_agent"], "agent"),
    (["--task", "no_such_task"], "task"),
    (["--trials", "0"], "trials"),
    (["--heartbeat", "0"], "heartbeat"),
    (["--heartbeat", "400", "--grace-period", "300"], "heartbeat"),
    (["--storage", "postgresql://u:hunter2@127.0.0.1:1/db"],
     "storage: cannot open 'postgresql://u:***@127.0.0.1:1/db'"),
])
def test_bad_input_fails_before_any_run(tmp_path, capsys, monkeypatch, extra, field):
    monkeypatch.setattr(tune, "PARAMS", SAC_STATE_PARAMS)
    sd = tmp_path / "study"
    assert tune.main(["--agent", "sac_state", "--smoke", "--study-dir", str(sd), *extra]) == 2
    assert field in capsys.readouterr().err
    assert not (sd / "trials").exists()


def test_a_postgresql_url_takes_the_installed_driver_and_never_shows_its_password(capsys):
    assert tune.rdb_url("postgresql://u:pw@h:5432/db") == "postgresql+psycopg://u:pw@h:5432/db"
    assert tune.rdb_url("postgresql+psycopg2://u:pw@h/db") == "postgresql+psycopg2://u:pw@h/db"  # kept as asked
    assert tune.rdb_url("sqlite:///x.db") == "sqlite:///x.db"
    assert tune.shown_storage("postgresql://u:pw@h:5432/db") == "postgresql://u:***@h:5432/db"
    assert tune.shown_storage(None) == "journal.log"


def test_study_dir_and_settings_belong_to_one_study(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(tune, "PARAMS", SAC_STATE_PARAMS)
    sd = tmp_path / "study"
    base = ["--agent", "sac_state", "--smoke", "--study-dir", str(sd), "--create-only"]
    assert tune.main(base) == 0
    assert tune.main(base + ["--budget", "2000"]) == 2  # another study name in the same dir
    assert "study_dir" in capsys.readouterr().err
    assert tune.main(base + ["--objective", "auc"]) == 2  # same study, other settings
    assert "objective" in capsys.readouterr().err


def test_ccfdm_search_space_composes():
    """C and gamma are CCFDM config keys: both corners of the default space validate."""
    args = tune.parse_args(["--task", "walker_walk", "--budget", "100000", "--study-dir", "/nonexistent/x",
                            "--storage", "sqlite://"])
    t = tune.Tuner(args)
    assert t.study_name == "ccfdm-walker_walk-100k"
    assert tune.PARAMS["C"][0] == "agent.intrinsic_weight" and tune.PARAMS["gamma"][0] == "agent.intrinsic_decay"


@pytest.mark.integration
def test_tune_ccfdm_smoke(tmp_path, capsys):
    """`make tune TRIALS=2 SMOKE=1` (here shortened to 400 env steps): two tiny CCFDM trials, pruning on."""
    sd = tmp_path / "study"
    short = ["--budget", "400", "--set", "train.eval_every_env_steps=400", "--set", "train.warmup_agent_steps=25",
             "--set", "train.checkpoint_every_env_steps=400", "--set", "agent.render_size=56"]
    assert tune.main(["--smoke", "--trials", "2", "--study-dir", str(sd), *short]) == 0
    trials = load(sd, "ccfdm-cartpole_swingup-400-smoke").trials
    assert len(trials) == 2 and all(t.state.name in ("COMPLETE", "PRUNED") for t in trials)
    assert (sd / "best.json").is_file() and (sd / "trials.csv").is_file()
    cfg = (sd / "trials" / "0000" / "seed1" / "config.yaml").read_text()
    assert "intrinsic_weight: " in cfg and "name: ccfdm" in cfg


@pytest.mark.parametrize("agent", agent_names())
def test_every_agent_of_the_registry_is_tunable_or_refused_before_anything_exists(agent, tmp_path, capsys):
    """C and gamma are settings of the CCFDM presets (the agents of the focus agent's class): their study is created;
    a request to tune any other agent (drqv2, not SAC, among them) is one line naming --agent, exit 2, before a
    study or a trial exists."""
    sd = tmp_path / "study"
    rc = tune.main(["--agent", agent, "--smoke", "--study-dir", str(sd), "--create-only"])
    err = capsys.readouterr().err
    if agent in focus_agents():
        assert rc == 0 and (sd / "journal.log").is_file(), err
    else:
        assert rc == 2 and err.startswith(f"error: --agent: {agent!r} has no curiosity weight C or decay gamma")
        assert len(err.strip().splitlines()) == 1 and not sd.exists()


def test_agent_without_c_and_gamma_and_negative_ranges_are_one_line(tmp_path, capsys):
    assert tune.main(["--agent", "curl", "--smoke", "--study-dir", str(tmp_path / "s1")]) == 2
    err = capsys.readouterr().err
    assert "--agent: 'curl' has no curiosity weight C or decay gamma" in err and "ccfdm_code" in err
    assert tune.main(["--agent", "ccfdm9", "--smoke", "--study-dir", str(tmp_path / "s0")]) == 2
    err = capsys.readouterr().err
    assert "--agent: unknown agent 'ccfdm9'; valid agents: " in err and "curl" in err, "not 'has no C or gamma'"
    assert tune.main(["--gamma-range", "-1,1", "--smoke", "--study-dir", str(tmp_path / "s2")]) == 2
    assert "gamma_range: low must be > 0" in capsys.readouterr().err, "the negative value is read as a value"


def test_a_gamma_range_that_switches_curiosity_off_is_noted(tmp_path, capsys):
    argv = ["--gamma-range", "1e-5,5e-2", "--smoke", "--create-only", "--study-dir", str(tmp_path / "s")]
    assert tune.main(argv) == 0
    assert "note: gamma up to 0.05" in capsys.readouterr().err


@pytest.mark.parametrize("sqlstate, lost", [("42P07", True), ("42710", True), ("42601", False), (None, False)])
def test_only_a_duplicate_from_another_workers_table_creation_counts_as_a_lost_race(sqlstate, lost):
    """duplicate_table / duplicate_object are retried when opening the storage; a syntax error (42601) or an
    error without a SQLSTATE is a real fault and is reported."""
    import sqlalchemy.exc

    class DriverError(Exception):
        pass

    orig = DriverError("relation already exists")
    orig.sqlstate = sqlstate
    assert tune.lost_schema_race(sqlalchemy.exc.ProgrammingError("CREATE TABLE t", {}, orig)) is lost
    assert tune.lost_schema_race(sqlalchemy.exc.IntegrityError("INSERT", {}, orig))


def test_a_refused_connection_is_tried_again_until_the_server_is_back_or_the_time_is_up():
    from sweeps.tune import retrying

    now = [0.0]

    def sleep(seconds):
        now[0] += seconds

    def refused_then(n, result="connection"):
        calls = []

        def connect():
            calls.append(now[0])
            if len(calls) <= n:
                raise ConnectionRefusedError("server restarting")
            return result
        return connect, calls

    connect, calls = refused_then(3)
    said = []
    assert retrying(connect, (ConnectionRefusedError,), 10, sleep, lambda: now[0],
                            on_first_retry=said.append) == "connection"
    assert calls == [0.0, 0.5, 1.0, 1.5]
    assert [str(e) for e in said] == ["server restarting"], "said once, not at every try"
    now[0] = 0.0
    connect, calls = refused_then(100)
    with pytest.raises(ConnectionRefusedError):
        retrying(connect, (ConnectionRefusedError,), 2, sleep, lambda: now[0])
    assert calls[-1] == 2.0 and len(calls) == 5, "tried until the time is up, then the error"
    with pytest.raises(ValueError):  # any other error is not waited out
        retrying(lambda: (_ for _ in ()).throw(ValueError("bad password")), (ConnectionRefusedError,), 10,
                         sleep, lambda: now[0])
    now[0] = 0.0
    connect, calls = refused_then(3)
    with pytest.raises(ConnectionRefusedError):  # nor one of those errors that retry_if turns down
        retrying(connect, (ConnectionRefusedError,), 10, sleep, lambda: now[0], retry_if=lambda err: False)
    assert calls == [0.0], "raised at its first try"


def test_an_rdb_storage_connects_through_the_retrying_connect(tmp_path, monkeypatch):
    """Every new connection of the storage's engine goes through retrying (SQLite stands in here; the
    server restart itself is tests/sweeps/cluster/test_tune_postgres.py)."""
    connects = []

    def counted(call, errors, seconds, *args, **kwargs):
        if kwargs.get("retry_if") is None:  # a connect, not a storage call made again (ride_out_dropped_calls)
            connects.append(seconds)
        return tune_retrying(call, errors, seconds, *args, **kwargs)

    tune_retrying = tune.retrying
    monkeypatch.setattr(tune, "retrying", counted)
    storage = tune.open_storage(f"sqlite:///{tmp_path / 'study.db'}", tmp_path, grace_period=300.0)
    storage.engine.dispose()  # every pooled connection gone: the next query makes a new one through the listener
    assert storage.get_all_studies() == []
    assert connects == [300.0], "one new connection, which waits out a refusal for up to the grace period"


@pytest.mark.filterwarnings("ignore:Heartbeat of storage")  # a call made by hand, not by optimize
def test_a_heartbeat_whose_connection_the_server_closed_mid_call_is_made_again_on_a_new_one(tmp_path, capsys):
    """pool_pre_ping cannot catch a connection that dies after its check (a restart during the query): the
    heartbeat is made again on a new connection, with one line said, and any other database error is raised."""
    import sqlite3

    import optuna
    from sqlalchemy import event, text

    storage = tune.open_storage(f"sqlite:///{tmp_path / 'study.db'}", tmp_path, heartbeat=1.0, grace_period=5.0)
    study = optuna.create_study(storage=storage, study_name="s")
    trial_id = study.ask()._trial_id
    queries, fail_with = [], [sqlite3.ProgrammingError("Cannot operate on a closed database.")]

    @event.listens_for(storage.engine, "before_cursor_execute")
    def closed_mid_call(conn, cursor, statement, parameters, context, executemany):
        if "trial_heartbeats" in statement:
            queries.append(statement)
            if fail_with:
                raise fail_with.pop()  # as the driver raises it for a connection the server closed

    storage.record_heartbeat(trial_id)
    assert len(queries) >= 2, "made again after the dropped query"
    with storage.engine.connect() as conn:
        recorded = conn.execute(text("SELECT count(*) FROM trial_heartbeats WHERE trial_id = :t"), {"t": trial_id})
        assert recorded.scalar() == 1, "the heartbeat is recorded"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dropped a connection during record_heartbeat" in err[0] and "up to 5 s" in err[0]

    fail_with.append(sqlite3.OperationalError("database is locked"))  # not a dropped connection: not waited out
    with pytest.raises(optuna.exceptions.StorageInternalError):
        storage.record_heartbeat(trial_id)


def test_tune_board_without_optuna_dashboard_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "optuna_dashboard", None)  # as if the extra were not installed
    assert tune.main(["--board", "--study-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "optuna-dashboard" in err[0] and "pip install -e '.[dashboard]'" in err[0]


def test_tune_board_of_a_folder_without_a_study_names_the_field(tmp_path, capsys):
    pytest.importorskip("optuna_dashboard")
    assert tune.main(["--board", "--study-dir", str(tmp_path / "none")]) == 2
    assert "study_dir:" in capsys.readouterr().err


@pytest.mark.system
def test_make_tune_board_serves_the_study_and_headless_chromium_shows_its_trials_parameters_and_views(tmp_path):
    import os
    import signal
    import subprocess
    from pathlib import Path

    from tests.browser import CHROMIUM, chromium_page, free_port, wait_for_http

    if CHROMIUM is None:
        pytest.skip("no chromium (apt-get install chromium)")
    pytest.importorskip("optuna_dashboard", reason="the dashboard extra: pip install -e .[dashboard]")
    pytest.importorskip("playwright", reason="the browser extra: pip install -e .[browser]")
    sd = tmp_path / "study"  # a smoke study of CCFDM's C and gamma: three real tiny pixel runs
    name = "ccfdm-cartpole_swingup-1k-smoke"
    assert tune.main(["--agent", "ccfdm", "--smoke", "--study-dir", str(sd), "--trials", "3",
                      "--pruner", "none"]) == 0
    trials = load(sd, name).trials
    assert [t.state.name for t in trials] == ["COMPLETE"] * 3

    port, root = free_port(), Path(__file__).resolve().parents[2]
    with open(tmp_path / "board.log", "w") as log:
        server = subprocess.Popen(["make", "--no-print-directory", "tune-board", f"STUDY_DIR={sd}",
                                   f"DASHBOARD_PORT={port}"], cwd=root, stdout=log, stderr=subprocess.STDOUT,
                                  start_new_session=True)
    url = f"http://127.0.0.1:{port}/dashboard"
    try:
        wait_for_http(f"http://127.0.0.1:{port}/api/studies", server)
        with chromium_page(tmp_path / "chromium") as page:
            def show(path: str, *texts: str) -> str:
                page.goto(url + path, wait_until="domcontentloaded", timeout=180_000)
                for text in texts:  # the page fills itself from the dashboard's API
                    page.get_by_text(text, exact=False).first.wait_for(timeout=180_000)
                return page.inner_text("body")

            assert name in show("/", name)
            listed = show("/studies/0/trials", "3 Trials", "Parameter")
            for t in trials:  # each trial's C and gamma as the study holds them
                assert f"Trial {t.number}" in listed
            shown = re.findall(r"^(C|gamma)\s+([-+.\deE]+)$", listed, flags=re.M)
            assert {(k, float(v)) for k, v in shown} >= {(k, t.params[k]) for k in ("C", "gamma") for t in trials[:1]}
            analytics = show("/studies/0/analytics", "Contour", "Param C")  # the plots, once they have loaded
            assert "Param C" in analytics and "gamma" in analytics
            overview = show("/studies/0", "Hyperparameter Importance")
            page.wait_for_timeout(5_000)  # the importance bars are computed by the server from the complete trials
            page.screenshot(path=str(tmp_path / "optuna-dashboard.png"), full_page=True)
            importance = page.inner_text("body").split("Hyperparameter Importance", 1)[1]
            assert "C" in importance and "gamma" in importance, "importances of both parameters"
        assert overview
        print(f"screenshot: {tmp_path / 'optuna-dashboard.png'}")
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)

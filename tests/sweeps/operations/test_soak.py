"""make soak: a short soak of real tiny runs passes every scenario and writes its report; bad counts and names are
refused.

The short soak runs one scenario per test (`--only`), so that the system tier's workers share its scenarios; the
uninterrupted runs they compare with are trained once per session (`soak_references`) and read by all of them, as
one soak's scenarios read its own."""

import fcntl
import json
import signal

import pytest

from sweeps.operations import soak
from tests.conftest import _shared_session_dir

SHORT = ["--kills", "4", "--signals", "2", "--seed", "1"]  # the short soak's counts and seed
# every scenario that needs no PostgreSQL server, longest first
SHORT_SCENARIOS = ["kill9", "signals", "damaged", "disk_full", "campaign_disk_full", "study_journal", "campaign",
                   "nonfinite"]
# the campaign's worker trains at nice 19, on what the other processes leave of the cores: those scenarios run with
# the tier's `alone` tests, before its workers take both cores
NICE_19 = {"campaign", "campaign_disk_full"}


@pytest.mark.parametrize("flag", ["--kills", "--signals"])
def test_a_count_below_one_is_refused_before_anything_runs(tmp_path, flag, capsys):
    assert soak.main([flag, "0", "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {flag}: must be >= 1, got 0"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("only, message", [
    ("kill9,bogus", "error: --only: unknown scenario bogus (of: kill9, signals,"),
    (",", "error: --only: no scenario named"),
    ("study_postgresql", "error: --only: study_postgresql needs --postgres")])
def test_a_bad_scenario_name_is_refused_before_anything_runs(tmp_path, only, message, capsys):
    assert soak.main(["--only", only, "--out", str(tmp_path / "out"), "--references", str(tmp_path / "refs")]) == 2
    assert capsys.readouterr().err.strip().startswith(message)
    assert not (tmp_path / "out").exists() and not (tmp_path / "refs").exists()


def test_the_short_soak_covers_every_scenario_without_a_server():
    needs_server = {"study_postgresql", "postgres_restart"}
    assert sorted(SHORT_SCENARIOS) == sorted(set(soak.SCENARIOS) - needs_server)


def test_the_study_scenarios_run_the_tuner_at_their_budgets(tmp_path):
    """The commands parse as the tuner's. The journal study's trials are the smoke runs; the restart's are longer,
    so that the restart lands mid-trial; on a database a dead worker's trial is failed within the scenario."""
    from sweeps import tune

    # [3:]: past `python -m sweeps.tune`
    journal = tune.parse_args(soak.study_command(tmp_path, "s", 3, None)[3:])
    restart = tune.parse_args(soak.study_command(tmp_path, "s", 3, "postgresql://h/db", soak.RESTART_TRIAL_BUDGET)[3:])
    assert (journal.smoke, journal.budget, journal.storage, journal.trials) == (True, None, None, 3)
    assert (restart.smoke, restart.storage) == (True, "postgresql://h/db")
    assert int(restart.budget) > tune.SMOKE_BUDGET
    assert (restart.heartbeat, restart.grace_period) == (2, 6)


CLEAN_EXIT = "...\ninterrupted by SIGINT at env step 0; no checkpoint yet: the same command starts it\n"


@pytest.mark.parametrize("status, had_meta, problems", [
    ("interrupted", True, []),
    (None, False, []),  # signalled before it wrote meta.json, and stopped before writing one
    ("interrupted", False, []),  # signalled before it wrote meta.json, which it wrote before its next safe point
    (None, True, ["status None"]),
    ("running", True, ["status running"]),
    ("running", False, ["status running"]),
    ("failed", False, ["status failed"]),
])
def test_a_signalled_run_must_end_interrupted_whenever_it_wrote_meta_json(status, had_meta, problems):
    assert soak.signal_exit_problems(signal.SIGINT, 130, 1.0, CLEAN_EXIT, status, had_meta) == problems


def test_a_signalled_run_that_exits_late_with_a_traceback_and_another_code_says_each():
    err = "Traceback (most recent call last):\nKeyboardInterrupt\n"
    assert soak.signal_exit_problems(signal.SIGTERM, 1, soak.EXIT_WITHIN_S + 1, err, "interrupted", True) == [
        "exit 1", f"{soak.EXIT_WITHIN_S + 1:.1f} s to exit", "a traceback", "last line 'KeyboardInterrupt'"]


@pytest.fixture(scope="session")
def soak_references(tmp_path_factory):
    """The soak's uninterrupted runs, trained once per session whichever worker asks first (each kind under a lock
    of its own, so that two workers train two kinds at once), and read by every scenario's soak."""
    root = _shared_session_dir(tmp_path_factory) / "soak-references"
    root.mkdir(exist_ok=True)

    def get(kinds) -> str:
        for kind in kinds:
            with open(root / f"{kind}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                soak.reference_run(root, kind)
        return str(root)

    return get


@pytest.mark.system
@pytest.mark.parametrize("scenario", [pytest.param(n, marks=[pytest.mark.alone] if n in NICE_19 else [])
                                      for n in SHORT_SCENARIOS])
def test_a_short_soak_survives_every_fault_it_injects(tmp_path, scenario, soak_references):
    # kill9 wants the state run first: a worker that starts with another scenario trains the pixel run meanwhile
    references = soak_references(sorted(soak.SCENARIOS[scenario][0], reverse=True))
    out = tmp_path / "out"
    assert soak.main([*SHORT, "--only", scenario, "--out", str(out), "--references", references]) == 0
    (path,) = out.glob("soak-*.json")
    report = json.loads(path.read_text())
    assert report["passed"]
    ran = {s["scenario"]: s for s in report["scenarios"]}
    assert set(ran) == {scenario}
    for s in ran.values():
        assert s["failures"] == [] and (s.get("skipped") or s["passes"] == s["injections"] > 0), s
    if scenario == "kill9":
        assert ran["kill9"]["injections"] == 4 and max(ran["kill9"]["env_steps_lost"]) <= 1000 + 8 * 20

"""The cluster tier's services stop however its session ends: a normal end, SIGTERM, Ctrl-C (SIGINT to the
process group), SIGHUP; and a session killed outright (SIGKILL) has what it left running stopped by the next
session, which refuses in one line while another live session holds its cluster.

Fast: the sessions are child pytest processes that use the tier's own fixture (`scratch`, conftest.py) and
`cluster_services.launch_daemon` as start_slurm and start_postgres do, with `sleep` as the daemons (detached
into their own sessions with pidfiles, as munged, slurmctld, slurmd and the postmaster are), in a folder of
their own (CCFDM_CLUSTER_BASE), so they never meet a real tier's services."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ccfdm.harness.provenance import PROJECT_ROOT
from tests.sweeps.cluster import cluster_services as services

DAEMONS = {"munged": signal.SIGTERM, "slurmctld": signal.SIGTERM, "slurmd": signal.SIGTERM,
           "postgres": signal.SIGQUIT}

HOLDER = '''
import json, os, sys, time
from pathlib import Path
from tests.sweeps.cluster import cluster_services as services

DAEMONS = @DAEMONS@
# a daemon as munged's and slurmd's start is one: it detaches into a session of its own, writes its pidfile, and the
# command that started it returns (Python, not `sh -c '... &'`, whose background job would ignore SIGINT and SIGQUIT)
DAEMONIZE = ("import subprocess, sys; p = subprocess.Popen(['sleep', '600'], start_new_session=True, "
             "stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL); "
             "open(sys.argv[1], 'w').write(str(p.pid))")


def test_hold_services(scratch):
    for name, sig in DAEMONS.items():
        pidfile = scratch / (name + ".pid")
        services.launch_daemon(scratch, name, pidfile, [sys.executable, "-c", DAEMONIZE, str(pidfile)], sig)
    ready = {"scratch": str(scratch), "daemons": services.running_daemons(scratch)}
    Path(os.environ["HOLDER_READY"] + ".part").write_text(json.dumps(ready))
    os.rename(os.environ["HOLDER_READY"] + ".part", os.environ["HOLDER_READY"])
    if os.environ["HOLDER_MODE"] == "hold":
        time.sleep(600)
'''


class Session:
    """A child pytest session that starts the fake services in the tier's scratch fixture and then holds them
    (`hold`) or ends (`return`)."""

    def __init__(self, tmp_path: Path, name: str, mode: str):
        test = tmp_path / "holder" / "test_holder.py"
        if not test.exists():
            test.parent.mkdir(exist_ok=True)
            test.write_text(HOLDER.replace("@DAEMONS@", repr({k: int(v) for k, v in DAEMONS.items()})))
            (test.parent / "pytest.ini").write_text("[pytest]\n")
        self.ready, self.log = tmp_path / f"{name}.ready", tmp_path / f"{name}.log"
        env = dict(os.environ, PYTHONPATH=str(PROJECT_ROOT), HOLDER_READY=str(self.ready), HOLDER_MODE=mode,
                   PYTEST_DISABLE_PLUGIN_AUTOLOAD="1", **{services.BASE_ENV: str(tmp_path / "base")})
        with self.log.open("w") as log:  # its own process group: a signal to it reaches none of the tests
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                 "-p", "tests.sweeps.cluster.conftest", "-c", str(test.parent / "pytest.ini"),
                 "--rootdir", str(test.parent), str(test)],
                cwd=test.parent, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)

    def daemons(self, timeout: float = 60) -> tuple[Path, dict[str, int]]:
        """Its scratch folder and the pids of its daemons, once all run."""
        deadline = time.time() + timeout
        while not self.ready.exists():
            assert self.proc.poll() is None and time.time() < deadline, self.output()
            time.sleep(0.05)
        ready = json.loads(self.ready.read_text())
        assert sorted(ready["daemons"]) == sorted(DAEMONS), (ready, self.output())
        return Path(ready["scratch"]), ready["daemons"]

    def wait(self, timeout: float = 60) -> int:
        return self.proc.wait(timeout=timeout)

    def output(self) -> str:
        return self.log.read_text()


@pytest.fixture
def sessions(tmp_path):
    started = []
    yield lambda name, mode: started.append(Session(tmp_path, name, mode)) or started[-1]
    for session in started:  # whatever a failed test left: the sessions, then their daemons
        if session.proc.poll() is None:
            os.killpg(session.proc.pid, signal.SIGKILL)
            session.proc.wait()
    for scratch in (tmp_path / "base").glob(f"{services.PREFIX}*"):
        services.stop_daemons(scratch, wait_for_pidfile=0)


def gone(pids) -> bool:
    deadline = time.time() + 10  # init reaps them
    while any(services.alive(pid) for pid in pids) and time.time() < deadline:
        time.sleep(0.05)
    return not any(services.alive(pid) for pid in pids)


def test_a_session_that_ends_stops_its_services_and_removes_its_folder(sessions):
    session = sessions("normal", "return")
    scratch, running = session.daemons()
    assert session.wait() == 0, session.output()
    assert gone(running.values()), running
    assert not scratch.exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP], ids=lambda s: s.name)
def test_an_interrupted_session_stops_its_services(sessions, sig):
    session = sessions("held", "hold")
    scratch, running = session.daemons()
    os.killpg(session.proc.pid, sig)  # SIGINT to the group, as Ctrl-C in a terminal sends it
    assert session.wait() != 0  # pytest's "interrupted"
    assert gone(running.values()), (running, session.output())
    assert f"logs kept in {scratch} (interrupted: {sig.name})" in session.output()


def test_the_next_session_stops_what_a_killed_one_left_running_and_refuses_beside_a_live_one(sessions):
    killed = sessions("killed", "hold")
    killed_scratch, orphans = killed.daemons()
    os.killpg(killed.proc.pid, signal.SIGKILL)  # no teardown: its daemons live on
    killed.wait()
    assert all(services.alive(pid) for pid in orphans.values())

    holder = sessions("holder", "hold")
    held_scratch, held = holder.daemons()
    assert gone(orphans.values()), "the next session stopped the killed one's daemons first"
    assert f"stopped what an interrupted earlier cluster tier left running in {killed_scratch}: " \
           in holder.output()

    refused = sessions("second", "return")
    assert refused.wait() == 3, refused.output()
    (line,) = [line for line in refused.output().splitlines() if "another cluster tier" in line]
    assert f"(pid {holder.proc.pid}) runs munged, slurmctld, slurmd, postgres from {held_scratch}" in line
    assert not refused.ready.exists()  # it started nothing
    assert all(services.alive(pid) for pid in held.values())  # nor stopped the live session's services

    os.killpg(holder.proc.pid, signal.SIGTERM)
    assert holder.wait() != 0
    assert gone(held.values())

"""The cluster tests run against real services, started once per session and always stopped again.

They belong to the system tier and run only under `make test-cluster` (part of `make test-system`, which
installs the services when missing and sets CCFDM_CLUSTER_TESTS=1); elsewhere they are skipped, saying how
to run them. The tests of the services' own start and stop (`test_cluster_teardown.py`) start no service and
run in the fast tier.

Stopped always: at the session's end, on a failure, and when the session is interrupted: Ctrl-C, SIGTERM
and SIGHUP all end it as a KeyboardInterrupt does, and pytest then tears the fixtures below down (later
signals are ignored until they are done). A session killed outright (SIGKILL) cannot; the next session
stops what it left running before it starts anything (`cluster_services.claim_scratch`), and refuses in
one line while another live session runs its cluster.
"""

import contextlib
import os
import shutil
from pathlib import Path

import pytest

from tests.sweeps.cluster import cluster_services as services

ENABLED = os.environ.get("CCFDM_CLUSTER_TESTS") == "1"
SERVICE_FREE = {"test_cluster_teardown.py"}  # fast: fake daemons (sleep), no Slurm or PostgreSQL


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).parent
    skip = pytest.mark.skip(reason="cluster tests start Slurm and PostgreSQL: run them with `make test-cluster`")
    for item in items:
        if here in Path(item.fspath).parents and Path(item.fspath).name not in SERVICE_FREE:
            item.add_marker(pytest.mark.system)  # the system tier (make test-system)
            if not ENABLED:
                item.add_marker(skip)


def say(request, line: str) -> None:
    """A line on the terminal, past pytest's capture (a fixture's own output is captured and shown only with a
    failure of the test it ran for)."""
    plugins = request.config.pluginmanager
    capture, reporter = plugins.get_plugin("capturemanager"), plugins.get_plugin("terminalreporter")
    with capture.global_and_fixture_disabled() if capture is not None else contextlib.nullcontext():
        if reporter is not None:
            reporter.write_line(line)
        else:
            print(line, flush=True)


@pytest.fixture(scope="session")
def scratch(request):
    """Keys, sockets, state, logs and the database: a world-traversable folder outside the checkout
    (<temp dir>/ccfdm-cluster-<random>), owned by this session; every daemon started in it is stopped at the
    end, however the session ends, and the folder removed unless a test failed or the session was
    interrupted (then its logs are kept and named)."""
    try:
        root, notes = services.claim_scratch()
    except services.ClusterBusy as err:
        pytest.exit(str(err), returncode=3)
    for note in notes:
        say(request, note)
    previous = services.catch_interrupts()
    os.environ[services.SCRATCH_ENV] = str(root)  # what the tests start carries it: stopped at the end too
    try:
        yield root
    finally:
        with services.uninterrupted():
            stopped = services.stop_daemons(root)
            os.environ.pop(services.SCRATCH_ENV, None)
        for sig, handler in previous.items():
            services.signal.signal(sig, handler)
        if stopped:  # what the fixtures that started them did not stop (a test's own daemons)
            say(request, f"cluster services stopped at the end: {', '.join(stopped)}")
        if request.session.testsfailed or services.interrupted():
            why = f" (interrupted: {', '.join(services.interrupted())})" if services.interrupted() else ""
            say(request, f"cluster services' logs kept in {root}{why}")
        else:
            shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="session")
def slurm(scratch):
    """A one-node Slurm cluster (munge, slurmctld, slurmd); SLURM_CONF is set for the session."""
    if services.missing_programs():
        pytest.fail(f"not installed: {', '.join(services.missing_programs())} (`make test-cluster` installs them)")
    if os.geteuid() != 0:
        pytest.skip("a one-node Slurm cluster needs root (slurmd runs jobs as their user)")
    try:
        cluster = services.start_slurm(scratch)
        os.environ["SLURM_CONF"] = str(cluster.conf)
        yield cluster
    finally:
        with services.uninterrupted():
            os.environ.pop("SLURM_CONF", None)
            services.stop_slurm(scratch)


@pytest.fixture(scope="session")
def postgres(scratch):
    """A PostgreSQL server with a throwaway user and database; yields its URL."""
    try:
        yield services.start_postgres(scratch / "postgres", registry=scratch)
    finally:
        with services.uninterrupted():
            services.stop_postgres(scratch / "postgres")

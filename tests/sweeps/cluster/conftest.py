"""The cluster tests run against real services, started once per session and always stopped again.

They belong to the system tier and run only under `make test-cluster` (part of `make test-system`, which
installs the services when missing and sets CCFDM_CLUSTER_TESTS=1); elsewhere they are skipped, saying how
to run them.
"""

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from tests.sweeps.cluster.cluster_services import (missing_programs, start_postgres, start_slurm, stop_postgres,
                                                   stop_slurm)

ENABLED = os.environ.get("CCFDM_CLUSTER_TESTS") == "1"


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).parent
    skip = pytest.mark.skip(reason="cluster tests start Slurm and PostgreSQL: run them with `make test-cluster`")
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.system)  # the system tier (make test-system)
            if not ENABLED:
                item.add_marker(skip)


@pytest.fixture(scope="session")
def scratch(request):
    """Keys, sockets, state, logs and the database: a world-traversable folder outside the checkout (the
    daemons and the postgres user must reach it), removed at the end unless a test failed (its logs)."""
    root = Path(tempfile.mkdtemp(prefix="ccfdm-cluster-"))
    root.chmod(0o755)
    yield root
    if request.session.testsfailed:
        print(f"\ncluster services' logs kept in {root}")
    else:
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="session")
def slurm(scratch):
    """A one-node Slurm cluster (munge, slurmctld, slurmd); SLURM_CONF is set for the session."""
    if missing_programs():
        pytest.fail(f"not installed: {', '.join(missing_programs())} (`make test-cluster` installs them)")
    if os.geteuid() != 0:
        pytest.skip("a one-node Slurm cluster needs root (slurmd runs jobs as their user)")
    try:
        cluster = start_slurm(scratch)
        os.environ["SLURM_CONF"] = str(cluster.conf)
        yield cluster
    finally:
        os.environ.pop("SLURM_CONF", None)
        stop_slurm(scratch)


@pytest.fixture(scope="session")
def postgres(scratch):
    """A PostgreSQL server with a throwaway user and database; yields its URL."""
    try:
        yield start_postgres(scratch / "postgres")
    finally:
        stop_postgres(scratch / "postgres")

"""A one-node Slurm cluster (munge, slurmctld, slurmd) and a PostgreSQL server, started for real in a
scratch folder and stopped again: what the cluster tests run against.

Everything lives under the scratch folder (keys, sockets, state, logs, the database's data directory) and
listens on free localhost ports, so it never touches a system-wide Slurm or PostgreSQL. Clients find the
cluster through SLURM_CONF (set in os.environ while it runs, so sbatch/squeue/scontrol in subprocesses
see it). Needs the Debian packages slurm-wlm, munge and postgresql (`make test-cluster` installs them).

    python tests/sweeps/cluster/cluster_services.py /tmp/scratch   # start both, print how to reach them, wait
"""

from __future__ import annotations

import contextlib
import getpass
import glob
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

SLURM_PROGRAMS = ("munged", "mungekey", "slurmctld", "slurmd", "sbatch", "squeue", "scontrol")
PARTITION = "cpu"


class ServiceError(RuntimeError):
    """A service did not start; the message names it and ends with its log."""


def missing_programs() -> list[str]:
    """Programs the services need that are not installed (PostgreSQL's server binaries are looked up too)."""
    missing = [p for p in SLURM_PROGRAMS if shutil.which(p) is None]
    if postgres_bin() is None:
        missing.append("postgresql (initdb, pg_ctl)")
    return missing


def postgres_bin() -> Path | None:
    """The server binaries' folder: on PATH, else Debian's /usr/lib/postgresql/<version>/bin."""
    if shutil.which("initdb") and shutil.which("pg_ctl"):
        return Path(shutil.which("initdb")).parent
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(Path(p).parts[-3]))
    return Path(found[-1]).parent if found else None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _log_tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def _wait(check, what: str, log: Path, timeout: float = 30.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if check():
            return
        time.sleep(0.3)
    raise ServiceError(f"{what} did not come up within {timeout:.0f} s; its log:\n{_log_tail(log)}")


def _kill_pidfile(path: Path, timeout: float = 15.0) -> None:
    try:
        pid = int(path.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return
    with contextlib.suppress(ProcessLookupError):
        os.kill(pid, signal.SIGTERM)
        deadline = time.time() + timeout
        while time.time() < deadline:
            os.kill(pid, 0)
            time.sleep(0.2)
        os.kill(pid, signal.SIGKILL)


# ---- munge + Slurm -----------------------------------------------------------------------------
@dataclass
class SlurmCluster:
    root: Path
    conf: Path
    node: str
    partition: str = PARTITION

    def env(self) -> dict[str, str]:
        return {"SLURM_CONF": str(self.conf)}

    def scontrol(self, *args: str) -> str:
        return subprocess.run(["scontrol", *args], capture_output=True, text=True, check=True,
                              env=dict(os.environ, **self.env())).stdout

    def job_ids(self) -> set[int]:
        """Every job the controller knows (finished ones are kept for MinJobAge)."""
        out = self.scontrol("show", "job", "--oneliner")
        return {int(word.split("=", 1)[1]) for line in out.splitlines() for word in line.split()
                if word.startswith("JobId=")}

    def jobs(self, since: set[int] = frozenset(), timeout: float = 60.0) -> list[dict[str, str]]:
        """The controller's records of the jobs not in `since`, once none of them is still running
        (a job's result file can appear before its batch script has exited)."""
        deadline = time.time() + timeout
        while True:
            out = self.scontrol("show", "job", "--oneliner")
            jobs = [dict(w.split("=", 1) for w in line.split() if "=" in w) for line in out.splitlines()
                    if "JobId=" in line]
            jobs = [j for j in jobs if int(j["JobId"]) not in since]
            if time.time() > deadline or not any(j["JobState"] in ("RUNNING", "COMPLETING") for j in jobs):
                return jobs
            time.sleep(1)


SLURM_CONF = """\
# A one-node test cluster: generated, scratch-local, CPU only.
ClusterName=ccfdm-test
SlurmctldHost={node}(127.0.0.1)
SlurmctldPort={ctld_port}
SlurmdPort={d_port}
SlurmUser={user}
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
# cred_expire is also how long a requeued job waits before it may start again (default 120 s)
AuthInfo=socket={munge_socket},cred_expire=10
StateSaveLocation={root}/state
SlurmdSpoolDir={root}/spool
SlurmctldPidFile={root}/slurmctld.pid
SlurmdPidFile={root}/slurmd.pid
SlurmctldLogFile={root}/slurmctld.log
SlurmdLogFile={root}/slurmd.log
# no cgroups in containers: track processes by parentage, no task binding, no accounting daemon
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
# finished jobs stay visible to scontrol for the tests' checks
MinJobAge=3600
KillWait=10
InactiveLimit=0
NodeName={node} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={mem_mb} State=UNKNOWN
PartitionName={partition} Nodes=ALL Default=YES MaxTime=INFINITE State=UP
"""


def start_slurm(root: Path) -> SlurmCluster:
    """munged with a fresh key, then slurmctld and slurmd on free ports; waits until the node is idle."""
    root.mkdir(parents=True, exist_ok=True)
    munge = root / "munge"
    munge.mkdir(mode=0o700, exist_ok=True)
    key = munge / "munge.key"
    subprocess.run(["mungekey", "--create", "--keyfile", str(key), "--bits", "1024", "--force"], check=True,
                   capture_output=True)
    key.chmod(0o400)
    munge_socket = munge / "munge.socket"
    subprocess.run(["munged", "--force", f"--key-file={key}", f"--socket={munge_socket}",
                    f"--pid-file={munge / 'munged.pid'}", f"--log-file={munge / 'munged.log'}",
                    f"--seed-file={munge / 'munged.seed'}"], check=True, capture_output=True)
    _wait(munge_socket.exists, "munged", munge / "munged.log")

    slurm = root / "slurm"
    for sub in ("state", "spool"):
        (slurm / sub).mkdir(parents=True, exist_ok=True)
    node = socket.gethostname().split(".")[0]
    mem_mb = int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20 * 0.8)
    conf = slurm / "slurm.conf"
    conf.write_text(SLURM_CONF.format(node=node, ctld_port=free_port(), d_port=free_port(), user=getpass.getuser(),
                                      munge_socket=munge_socket, root=slurm, cpus=os.cpu_count(), mem_mb=mem_mb,
                                      partition=PARTITION))
    env = dict(os.environ, SLURM_CONF=str(conf))
    subprocess.run(["slurmctld", "-i"], env=env, check=True, capture_output=True)
    subprocess.run(["slurmd", "-N", node], env=env, check=True, capture_output=True)
    cluster = SlurmCluster(root=slurm, conf=conf, node=node)

    def node_idle() -> bool:
        got = subprocess.run(["sinfo", "-h", "-o", "%T"], env=env, capture_output=True, text=True)
        return got.returncode == 0 and got.stdout.strip() == "idle"

    _wait(node_idle, "slurmctld/slurmd (node idle)", slurm / "slurmctld.log", timeout=60)
    return cluster


def stop_slurm(root: Path) -> None:
    """Cancel every job, then stop slurmd, slurmctld and munged (in that order)."""
    slurm = root / "slurm"
    conf = slurm / "slurm.conf"
    if conf.exists():
        subprocess.run(["scancel", "--full", "--user", getpass.getuser()], env=dict(os.environ, SLURM_CONF=str(conf)),
                       capture_output=True, timeout=30)
    for pidfile in (slurm / "slurmd.pid", slurm / "slurmctld.pid", root / "munge" / "munged.pid"):
        _kill_pidfile(pidfile)


# ---- PostgreSQL --------------------------------------------------------------------------------
@dataclass
class Postgres:
    url: str  # postgresql://user:password@127.0.0.1:port/database
    data: Path


PG_USER, PG_PASSWORD, PG_DATABASE = "ccfdm", "ccfdm-test", "ccfdm_test"


def _as_server_user(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    """PostgreSQL refuses to run as root: as root, run it as the `postgres` system user."""
    if os.geteuid() == 0:
        cmd = ["runuser", "-u", "postgres", "--", *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def start_postgres(root: Path) -> Postgres:
    """initdb into a scratch data directory, start the server on a free port (localhost, password
    authentication over TCP), create a throwaway user and database."""
    bin_dir = postgres_bin()
    if bin_dir is None:
        raise ServiceError("postgresql: initdb/pg_ctl not found")
    root.mkdir(parents=True, exist_ok=True)
    data, log = root / "data", root / "postgres.log"
    if os.geteuid() == 0:
        owner = pwd.getpwnam("postgres")
        os.chown(root, owner.pw_uid, owner.pw_gid)
    got = _as_server_user([str(bin_dir / "initdb"), "-D", str(data), "-U", "postgres", "-E", "UTF8",
                           "--auth-local=trust", "--auth-host=scram-sha-256"])
    if got.returncode != 0:
        raise ServiceError(f"postgresql: initdb failed: {got.stderr.strip()[-800:]}")
    port = free_port()
    got = _as_server_user([str(bin_dir / "pg_ctl"), "-D", str(data), "-l", str(log), "-w", "-t", "60",
                           "-o", f"-c listen_addresses=127.0.0.1 -p {port} -k {root}", "start"])
    if got.returncode != 0:
        raise ServiceError(f"postgresql: pg_ctl start failed: {got.stderr.strip()}\n{_log_tail(log)}")
    sql = [f"CREATE USER {PG_USER} PASSWORD '{PG_PASSWORD}'", f"CREATE DATABASE {PG_DATABASE} OWNER {PG_USER}"]
    for statement in sql:
        got = _as_server_user(["psql", "-h", str(root), "-p", str(port), "-U", "postgres", "-v", "ON_ERROR_STOP=1",
                               "-c", statement])
        if got.returncode != 0:
            raise ServiceError(f"postgresql: {statement!r} failed: {got.stderr.strip()}")
    return Postgres(url=f"postgresql://{PG_USER}:{PG_PASSWORD}@127.0.0.1:{port}/{PG_DATABASE}", data=data)


def stop_postgres(root: Path) -> None:
    bin_dir, data = postgres_bin(), root / "data"
    if bin_dir is not None and (data / "postmaster.pid").exists():
        _as_server_user([str(bin_dir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"], timeout=60)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


if __name__ == "__main__":  # start both by hand, e.g. to try the commands of docs/sweeps.md; Ctrl-C (or SIGTERM) stops them
    scratch = Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/ccfdm-cluster")
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        cluster = start_slurm(scratch)
        pg = start_postgres(scratch / "postgres")
        print(f"export SLURM_CONF={cluster.conf}   # partition {cluster.partition}\nstorage: {pg.url}", flush=True)
        signal.pause()
    except KeyboardInterrupt:
        pass
    finally:
        stop_postgres(scratch / "postgres")
        stop_slurm(scratch)

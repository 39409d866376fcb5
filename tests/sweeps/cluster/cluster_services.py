"""A one-node Slurm cluster (munge, slurmctld, slurmd) and a PostgreSQL server, started for real in a
scratch folder and stopped again: what the cluster tests run against.

Everything lives under the scratch folder (keys, sockets, state, logs, the database's data directory) and
listens on free localhost ports, so it never touches a system-wide Slurm or PostgreSQL. Clients find the
cluster through SLURM_CONF (set in os.environ while it runs, so sbatch/squeue/scontrol in subprocesses
see it). Needs the Debian packages slurm-wlm, munge and postgresql (`make test-cluster` installs them).

Every daemon is registered in its scratch folder before it is started (`<scratch>/daemons`: its name, its
pidfile, its stop signal), and the folder names its owner (`<scratch>/owner`: the process that started it).
`stop_daemons` stops what a folder registered, whoever calls it: the owner on its way out (also on SIGTERM,
SIGHUP and Ctrl-C, see conftest.py), or the next tier (`claim_scratch`), which first stops the daemons a
killed owner (SIGKILL) left running and refuses to start a second cluster beside a live owner's.

    python tests/sweeps/cluster/cluster_services.py /tmp/scratch   # start both, print how to reach them, wait
"""

from __future__ import annotations

import contextlib
import fcntl
import getpass
import glob
import os
import pwd
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

SLURM_PROGRAMS = ("munged", "mungekey", "slurmctld", "slurmd", "sbatch", "squeue", "scontrol")
PARTITION = "cpu"
PREFIX = "ccfdm-cluster"  # the scratch folders: <base>/ccfdm-cluster-<random> (the tier), or one named by hand
BASE_ENV = "CCFDM_CLUSTER_BASE"  # the folder they live in (default: the temp dir); the teardown tests use their own
SCRATCH_ENV = "CCFDM_CLUSTER_SCRATCH"  # set by the tier's session: every process it starts carries its scratch folder


class ServiceError(RuntimeError):
    """A service did not start; the message names it and ends with its log."""


class ClusterBusy(ServiceError):
    """Another live tier (or a cluster started by hand) runs its services: a second one is not started beside it."""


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


# ---- processes, the daemons' registry, the owner --------------------------------------------
def _stat(pid: int) -> list[str] | None:
    """/proc/<pid>/stat's fields after the command name (state first), or None if no such live process (a
    zombie counts as gone: it is only waiting for a parent that may never reap it)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return None if fields[0] in ("Z", "X") else fields


def alive(pid: int) -> bool:
    return pid > 0 and _stat(pid) is not None


def _start_ticks(pid: int) -> int | None:
    """When the process started (clock ticks since boot): with its pid, what tells it from a later one."""
    fields = _stat(pid)
    return int(fields[19]) if fields else None


def _boot_time() -> float:
    for line in Path("/proc/stat").read_text().splitlines():
        if line.startswith("btime "):
            return float(line.split()[1])
    return 0.0


def _pidfile_pid(path: Path) -> int | None:
    """The live process a pidfile names, or None: no file, no such process, or a later process that reuses
    the pid (it started after the file was written)."""
    try:
        pid, written = int(path.read_text().split()[0]), path.stat().st_mtime
    except (OSError, ValueError, IndexError):
        return None
    ticks = _start_ticks(pid)
    if ticks is None:
        return None
    started = _boot_time() + ticks / os.sysconf("SC_CLK_TCK")
    return pid if started <= written + 2 else None


def _stop_pids(pids: list[int], sig: int = signal.SIGTERM, timeout: float = 15.0) -> None:
    """`sig` to each, then SIGKILL to those still alive after `timeout` s; returns once they are gone."""
    for kill, wait in ((sig, timeout), (signal.SIGKILL, 5.0)):
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, kill)
        deadline = time.time() + wait
        while any(map(alive, pids)) and time.time() < deadline:
            time.sleep(0.1)
        pids = [pid for pid in pids if alive(pid)]
        if not pids:
            return


def launch_daemon(root: Path, name: str, pidfile: Path, cmd: list[str], stop_signal: int = signal.SIGTERM,
                  **run) -> subprocess.CompletedProcess:
    """Register the daemon in `root` (before it exists, so that no interrupt can leave it unregistered), then run
    `cmd`, which starts it in the background (it writes `pidfile`) and returns (`check=True` unless told); once
    its pidfile is there (10 s at most), the registry says so: from then on a missing pidfile means it ended."""
    with open(root / "daemons", "a") as f:
        f.write(f"{name}\t{int(stop_signal)}\t{pidfile}\n")
    done = subprocess.run(cmd, **{"check": True, "capture_output": True, **run})
    deadline = time.time() + 10
    while done.returncode == 0 and not pidfile.exists() and time.time() < deadline:
        time.sleep(0.05)
    if pidfile.exists():
        with open(root / "daemons", "a") as f:
            f.write(f"{name}\tup\n")
    return done


# where start_slurm and start_postgres have their daemons write their pidfiles, for folders without a registry
# (a tier from before it was kept)
LAYOUT = (("munged", signal.SIGTERM, "munge/munged.pid"), ("slurmctld", signal.SIGTERM, "slurm/slurmctld.pid"),
          ("slurmd", signal.SIGTERM, "slurm/slurmd.pid"), ("postgres", signal.SIGQUIT, "postgres/data/postmaster.pid"))


def registered_daemons(root: Path) -> list[tuple[str, int, Path, bool]]:
    """(name, stop signal, pidfile, whether it was seen up) of every daemon started for `root`, in the order they
    were started."""
    try:
        lines = [line.split("\t", 2) for line in (root / "daemons").read_text().splitlines()]
    except OSError:
        return [(name, int(sig), root / pidfile, True) for name, sig, pidfile in LAYOUT] if root.is_dir() else []
    up = {fields[0] for fields in lines if fields[1:] == ["up"]}
    return [(name, int(sig), Path(pidfile), name in up) for name, sig, pidfile in (f for f in lines if len(f) == 3)]


def running_daemons(root: Path) -> dict[str, int]:
    """name: pid of each of `root`'s daemons that still runs."""
    found = {name: _pidfile_pid(pidfile) for name, _, pidfile, _ in registered_daemons(root)}
    return {name: pid for name, pid in found.items() if pid is not None}


def cluster_processes(root: Path) -> list[int]:
    """The processes that run with this cluster's SLURM_CONF or with SCRATCH_ENV=`root` in their environment,
    this one and its parents aside: slurmstepd and the jobs' processes, which outlive a stopped (or killed)
    slurmd, and what the tests started (the tuning workers)."""
    needles = {f"SLURM_CONF={root / 'slurm' / 'slurm.conf'}".encode(), f"{SCRATCH_ENV}={root}".encode()}
    spared, pid = set(), os.getpid()
    while pid > 1 and pid not in spared:
        spared.add(pid)
        fields = _stat(pid)
        pid = int(fields[1]) if fields else 0
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit() and int(entry.name) not in spared:
            with contextlib.suppress(OSError):
                if needles.intersection((entry / "environ").read_bytes().split(b"\0")):
                    found.append(int(entry.name))
    return found


def stop_daemons(root: Path, names: tuple[str, ...] | None = None, wait_for_pidfile: float = 10.0) -> list[str]:
    """Stop every daemon registered in `root` (or those of `names`), the last started first, then what is left of
    the cluster's processes (`cluster_processes`); returns '<name> (pid <n>)' for each one stopped. A daemon
    registered whose pidfile is not there yet (its start was interrupted) is waited for, `wait_for_pidfile` s
    at most; one seen up whose pidfile is gone has ended."""
    stopped = []
    for name, sig, pidfile, up in reversed(registered_daemons(root)):
        if names is not None and name not in names:
            continue
        deadline = time.time() + (0 if up else wait_for_pidfile)
        while not pidfile.exists() and time.time() < deadline:
            time.sleep(0.2)
        pid = _pidfile_pid(pidfile)
        if pid is not None:
            _stop_pids([pid], sig)
            stopped.append(f"{name} (pid {pid})")
    if names is None or "slurmd" in names:  # then what is left of the jobs (and, at the end, of the tests)
        leftover = [pid for pid in cluster_processes(root) if alive(pid)]
        _stop_pids(leftover, timeout=5)
        stopped += [f"a job's or a test's process (pid {pid})" for pid in leftover]
    return stopped


def own(root: Path) -> None:
    """Record this process as the owner of `root`'s services."""
    pid = os.getpid()
    (root / "owner").write_text(f"{pid} {_start_ticks(pid)}\n")


def live_owner(root: Path) -> int | None:
    """The pid of `root`'s owner if that process still runs, else None."""
    try:
        pid, ticks = (int(word) for word in (root / "owner").read_text().split())
    except (OSError, ValueError):
        return None
    return pid if _start_ticks(pid) == ticks else None


def scratch_base() -> Path:
    return Path(os.environ.get(BASE_ENV) or tempfile.gettempdir())


def _stop_stale_in(root: Path) -> str | None:
    """Stop the daemons still running from `root` if its owner is gone (killed), saying which in one line;
    ClusterBusy, naming it, if its owner is alive."""
    running = running_daemons(root)
    if not running:
        return None
    if not (root / "owner").exists():
        raise ClusterBusy(f"{', '.join(f'{n} (pid {p})' for n, p in running.items())} run from {root}, which names "
                          f"no owner (a cluster tier from before owners were recorded): not starting a second cluster "
                          f"beside them (stop them: kill {' '.join(map(str, running.values()))})")
    owner = live_owner(root)
    if owner is not None and owner != os.getpid():
        raise ClusterBusy(f"another cluster tier (pid {owner}) runs {', '.join(running)} from {root}: not starting "
                          f"a second cluster beside it (wait for it to end, or stop it: kill {owner})")
    stopped = stop_daemons(root, wait_for_pidfile=0)
    return f"stopped what an interrupted earlier cluster tier left running in {root}: {', '.join(stopped)}"


def stop_stale(base: Path, also: Path | None = None) -> list[str]:
    """`_stop_stale_in` for each scratch folder in `base` (and `also`): the notes of what was stopped."""
    folders = [p for p in sorted(base.glob(f"{PREFIX}*")) if p.is_dir()]
    if also is not None and also.is_dir() and also not in folders:
        folders.append(also)
    return [note for note in map(_stop_stale_in, folders) if note]


@contextlib.contextmanager
def _base_lock(base: Path):
    """One tier at a time between looking at the others and claiming a folder (two tiers starting together)."""
    with open(base / f".{PREFIX}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def claim_scratch(root: Path | None = None) -> tuple[Path, list[str]]:
    """A scratch folder owned by this process (`root`, else a new <base>/ccfdm-cluster-<random>) and what
    `stop_stale` stopped first. Raises ClusterBusy beside a live tier's or hand-started cluster's daemons.
    The folder is world-traversable (the daemons and the postgres user must reach it)."""
    base = scratch_base() if root is None else root.parent
    base.mkdir(parents=True, exist_ok=True)
    with _base_lock(base):
        notes = stop_stale(base, also=root)
        if root is None:
            root = Path(tempfile.mkdtemp(prefix=f"{PREFIX}-", dir=base))
        root.mkdir(parents=True, exist_ok=True)
        (root / "daemons").unlink(missing_ok=True)  # an earlier run's, all stopped
        root.chmod(0o755)
        own(root)
    return root, notes


_interrupted: list[str] = []


def _interrupt(signum, frame):
    """SIGTERM, SIGHUP and SIGINT as Ctrl-C: a KeyboardInterrupt where the main thread is, once; later signals are
    ignored, so that the teardown it leads to stops every service."""
    _interrupted.append(signal.Signals(signum).name)
    for sig in INTERRUPTS:
        signal.signal(sig, signal.SIG_IGN)
    raise KeyboardInterrupt(signal.Signals(signum).name)


INTERRUPTS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def interrupted() -> list[str]:
    """The signals that interrupted this process (through `catch_interrupts`)."""
    return list(_interrupted)


def catch_interrupts() -> dict:
    """Make SIGTERM, SIGHUP and SIGINT raise KeyboardInterrupt (main thread only); returns the handlers they had."""
    return {sig: signal.signal(sig, _interrupt) for sig in INTERRUPTS}


@contextlib.contextmanager
def uninterrupted():
    """A teardown that no signal cuts short: SIGINT, SIGTERM and SIGHUP are ignored inside, then restored."""
    previous = {sig: signal.signal(sig, signal.SIG_IGN) for sig in INTERRUPTS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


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
    """munged with a fresh key, then slurmctld and slurmd on free ports (each registered in `root` before it
    starts: `stop_daemons`); waits until the node is idle."""
    root.mkdir(parents=True, exist_ok=True)
    munge = root / "munge"
    munge.mkdir(mode=0o700, exist_ok=True)
    key = munge / "munge.key"
    subprocess.run(["mungekey", "--create", "--keyfile", str(key), "--bits", "1024", "--force"], check=True,
                   capture_output=True)
    key.chmod(0o400)
    munge_socket = munge / "munge.socket"
    launch_daemon(root, "munged", munge / "munged.pid",
                  ["munged", "--force", f"--key-file={key}", f"--socket={munge_socket}",
                   f"--pid-file={munge / 'munged.pid'}", f"--log-file={munge / 'munged.log'}",
                   f"--seed-file={munge / 'munged.seed'}"])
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
    launch_daemon(root, "slurmctld", slurm / "slurmctld.pid", ["slurmctld", "-i"], env=env)
    launch_daemon(root, "slurmd", slurm / "slurmd.pid", ["slurmd", "-N", node], env=env)
    cluster = SlurmCluster(root=slurm, conf=conf, node=node)

    def node_idle() -> bool:
        got = subprocess.run(["sinfo", "-h", "-o", "%T"], env=env, capture_output=True, text=True)
        return got.returncode == 0 and got.stdout.strip() == "idle"

    _wait(node_idle, "slurmctld/slurmd (node idle)", slurm / "slurmctld.log", timeout=60)
    return cluster


def stop_slurm(root: Path) -> None:
    """Cancel every job and give it KillWait to end, then stop what is left of the jobs, slurmd, slurmctld and
    munged (in that order)."""
    conf = root / "slurm" / "slurm.conf"
    if conf.exists() and running_daemons(root).get("slurmctld"):
        env = dict(os.environ, SLURM_CONF=str(conf))
        with contextlib.suppress(subprocess.SubprocessError):
            subprocess.run(["scancel", "--full", "--user", getpass.getuser()], env=env, capture_output=True, timeout=30)
            deadline = time.time() + 15
            while time.time() < deadline:
                got = subprocess.run(["squeue", "-h"], env=env, capture_output=True, text=True, timeout=30)
                if got.returncode != 0 or not got.stdout.strip():
                    break
                time.sleep(0.5)
    stop_daemons(root, names=("slurmd", "slurmctld", "munged"))


# ---- PostgreSQL --------------------------------------------------------------------------------
@dataclass
class Postgres:
    url: str  # postgresql://user:password@127.0.0.1:port/database
    data: Path


PG_USER, PG_PASSWORD, PG_DATABASE = "ccfdm", "ccfdm-test", "ccfdm_test"


def _server_cmd(cmd: list[str]) -> list[str]:
    """PostgreSQL refuses to run as root: as root, run it as the `postgres` system user."""
    return ["runuser", "-u", "postgres", "--", *cmd] if os.geteuid() == 0 else cmd


def _as_server_user(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(_server_cmd(cmd), capture_output=True, text=True, **kw)


def start_postgres(root: Path, registry: Path | None = None) -> Postgres:
    """initdb into a scratch data directory, start the server on a free port (localhost, password
    authentication over TCP; registered in `registry`, default `root`, before it starts: `stop_daemons`),
    create a throwaway user and database."""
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
    # SIGQUIT is the postmaster's immediate shutdown (pg_ctl -m immediate)
    got = launch_daemon(registry or root, "postgres", data / "postmaster.pid",
                        _server_cmd([str(bin_dir / "pg_ctl"), "-D", str(data), "-l", str(log), "-w", "-t", "60",
                                     "-o", f"-c listen_addresses=127.0.0.1 -p {port} -k {root}", "start"]),
                        stop_signal=signal.SIGQUIT, check=False, text=True)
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


# Start both by hand, e.g. to try the commands of docs/sweeps.md; Ctrl-C (or SIGTERM, SIGHUP) stops them.
if __name__ == "__main__":
    try:
        scratch, notes = claim_scratch(Path(sys.argv[1] if len(sys.argv) > 1 else f"/tmp/{PREFIX}").absolute())
    except ClusterBusy as err:
        sys.exit(str(err))
    for note in notes:
        print(note, file=sys.stderr)
    catch_interrupts()
    try:
        cluster = start_slurm(scratch)
        pg = start_postgres(scratch / "postgres", registry=scratch)
        print(f"export SLURM_CONF={cluster.conf}   # partition {cluster.partition}\nstorage: {pg.url}", flush=True)
        while True:
            signal.pause()
    except KeyboardInterrupt:
        pass
    finally:
        with uninterrupted():
            stop_postgres(scratch / "postgres")
            stop_slurm(scratch)
            stop_daemons(scratch)

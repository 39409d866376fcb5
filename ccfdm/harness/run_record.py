"""A run's record: the one module of everything a run directory holds, all standard library (the analysis
reads runs with it, without torch; the checkpoint's read and write import torch where they run).

    the layout     the files' names, the one path of a run (`run_dir_for`), finding runs below a folder (`find_runs`)
    the writes     the suite's one atomic write (`atomic_write`) and what counts as a full disk
    the logs       the CSV logs' columns (eval.csv, train.csv), their writer (`CSVLog`) and readers (`read_eval`)
    the record     `RunRecord`, the one owner of a run directory's records through the run's life: config.yaml,
                   meta.json (sealed by a digest of its own fields, rewritten atomically on every change), the CSV
                   logs, the checkpoint, and the digests of the record files a checkpoint vouches for

    <run_dir>/config.yaml          the resolved config (Hydra/OmegaConf)
    <run_dir>/meta.json            provenance and status (running / finished / failed / pruned / interrupted)
    <run_dir>/eval.csv             env_step, agent_step, mean_return, std_return, episode_returns, wall_time_s
    <run_dir>/train.csv            losses, temperature, entropy, steps/s, and what an agent adds
    <run_dir>/checkpoints/         latest.pt + replay chunks (git-ignored; large)
    <run_dir>/tensorboard/         TensorBoard events, a view of the CSVs (git-ignored; ccfdm.harness.tensorboard_sink)
    <run_dir>/rerun/               Rerun recordings (ccfdm.view); final.rrd, a finished run's final agent, is committed

The small records are what gets committed to results/; checkpoints are not.
"""

from __future__ import annotations

import csv
import errno
import hashlib
import json
import math
import os
import shutil
import zipfile
from pathlib import Path

from ccfdm.harness import faults
from ccfdm.harness.benchmark import budget_label
from ccfdm.harness.provenance import now_iso

# ---- the layout of a run directory -----------------------------------------------------------------------------------

# The files of a run directory (see the module docstring) and what they hold.
CONFIG_NAME, META_NAME, EVAL_NAME, TRAIN_NAME = "config.yaml", "meta.json", "eval.csv", "train.csv"

CHECKPOINT_DIR, CHECKPOINT_NAME, REPLAY_DIR = "checkpoints", "latest.pt", "replay"

STOP_NAME = "STOP"  # <run_dir>/STOP: the running trainer checkpoints at its next episode end and exits

FINAL_AGENT_NAME = "final_agent.pt"  # a finished campaign run's networks (no replay)

GENERALIZATION_CSV, GENERALIZATION_JSON = "generalization.csv", "generalization.json"  # by ccfdm.generalize

RERUN_DIR = "rerun"  # Rerun recordings of a run (ccfdm.view); only the final one is committed
FINAL_RECORDING = f"{RERUN_DIR}/final.rrd"  # a finished run's final agent, one episode (ccfdm.view --final)
FINAL_RECORDING_MAX_BYTES = 3 * 2 ** 20

GENERALIZATION_NAMES = (GENERALIZATION_CSV, GENERALIZATION_JSON)

# What results/ commits of a run (never checkpoints or replay).
SMALL_RECORDS = (CONFIG_NAME, META_NAME, EVAL_NAME, TRAIN_NAME, *GENERALIZATION_NAMES)
BINARY_RECORDS = (FINAL_RECORDING,)  # committed as they are: they name no path

STATUSES = ("running", "finished", "failed", "pruned", "interrupted")  # meta.json "status"


def run_dir_for(runs_root, task: str, method: str, env_steps: int, seed: int) -> str:
    """The one layout of run directories: <runs_root>/<task>/<method>/<budget>/seed<k> (budget as 100k, 500k), the
    trainer's default run_dir (under results/runs) and every sweep's. A run dir holds one run: the same command
    resumes it, another config is refused there."""
    return str(Path(str(runs_root)) / task / method / budget_label(int(env_steps)) / f"seed{seed}")


def find_runs(root: Path) -> list[Path]:
    """Every run directory below `root` (a folder holding meta.json, not inside a checkpoint folder), sorted."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(m.parent for m in root.rglob(META_NAME) if CHECKPOINT_DIR not in m.relative_to(root).parts)


# ---- writes that a kill or a full disk cannot leave half done --------------------------------------------------------

# The errors of a write that ran out of room (a full device, a quota).
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


_LOW_SPACE_BYTES = 64 * 1024


class DiskFull(OSError):
    """A write that ran out of space, with the path it was writing (its `filename`)."""

    def __init__(self, path: Path):
        super().__init__(errno.ENOSPC, "no space left on the device", str(path))


def out_of_space(exc: BaseException, directory: Path) -> bool:
    """Whether a failed write ran out of space: ENOSPC / EDQUOT, or (writers such as torch.save that report a
    failed write without its errno) an error while the directory's device has all but no space left."""
    if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
        return True
    if isinstance(exc, (KeyboardInterrupt, SystemExit)):
        return False
    try:
        return shutil.disk_usage(directory).free < _LOW_SPACE_BYTES
    except OSError:
        return False


def atomic_write(path: Path, write, tmp_name: str | None = None) -> None:
    """The one atomic write of the suite: `write(f)` into a temporary file beside `path`, fsync, rename. A kill
    leaves the old file or the new one, never a part. A write that fails removes its temporary file (a full disk
    gets its room back) and leaves the old file; out of space, it raises DiskFull naming `path`. `tmp_name`:
    another temporary name (writers that may run at once, or a suffix a library insists on)."""
    tmp = path.with_name(tmp_name or path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
    except BaseException as exc:
        full = out_of_space(exc, path.parent)
        tmp.unlink(missing_ok=True)
        if full:
            raise DiskFull(path) from exc
        raise
    os.replace(tmp, path)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


# ---- the CSV logs and their readers ----------------------------------------------------------------------------------

EVAL_FIELDS = ["env_step", "agent_step", "mean_return", "std_return", "episode_returns", "wall_time_s"]


NUMERIC_EVAL_FIELDS = ("env_step", "agent_step", "mean_return", "std_return", "wall_time_s")


class EvalFormatError(ValueError):
    """An eval.csv that cannot be trusted (truncated, missing columns, non-numeric, duplicates)."""


def read_eval(path: Path) -> list[dict]:
    """eval.csv, validated: one dict per evaluation (numbers as float, env_step and agent_step as int,
    episode_returns as a list), strictly increasing env_step, each mean the mean of its episodes.
    EvalFormatError names the first problem."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            raw = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise EvalFormatError(f"eval.csv unreadable: {str(err).strip()}") from None
    missing = [c for c in EVAL_FIELDS if c not in header]
    if missing:
        raise EvalFormatError(f"eval.csv missing column(s): {', '.join(missing)}")
    rows = []
    for line, r in enumerate(raw, 2):  # line 1 is the header
        row = {}
        for col in NUMERIC_EVAL_FIELDS:
            try:
                value = float(r[col])
            except (TypeError, ValueError):
                value = math.nan
            if not math.isfinite(value):  # a truncated last line leaves the trailing columns empty
                raise EvalFormatError(f"eval.csv column '{col}' empty or non-numeric at line {line} (truncated?)")
            row[col] = value
        if row["env_step"] != round(row["env_step"]):
            raise EvalFormatError("eval.csv column 'env_step' has non-integer values")
        row["env_step"], row["agent_step"] = int(row["env_step"]), int(row["agent_step"])
        text = r.get("episode_returns")
        if not isinstance(text, str) or not text.strip():
            raise EvalFormatError(f"eval.csv column 'episode_returns' empty at line {line}")
        try:
            episodes = [float(v) for v in text.split(";")]
        except ValueError:
            raise EvalFormatError(f"eval.csv column 'episode_returns' non-numeric at line {line}") from None
        mean = sum(episodes) / len(episodes)
        if not math.isclose(mean, row["mean_return"], abs_tol=max(1.0, 1e-3 * abs(row["mean_return"]))):
            raise EvalFormatError(f"eval.csv line {line}: mean_return {row['mean_return']:g} != mean of "
                                  f"episode_returns {mean:g}")
        row["episode_returns"] = episodes
        rows.append(row)
    steps = [r["env_step"] for r in rows]
    duplicates = sorted({s for s in steps if steps.count(s) > 1})
    if duplicates:
        raise EvalFormatError(f"eval.csv duplicate env_step rows: {duplicates}")
    if steps != sorted(steps):
        raise EvalFormatError("eval.csv column 'env_step' is not increasing")
    return rows


def read_rows(path: Path) -> list[dict]:
    """A record CSV's rows as dicts of text, unvalidated ([] where there is no file): what progress views read
    (eval.csv's validated reader is `read_eval`)."""
    if not Path(path).is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def eval_returns(run_dir: Path) -> dict[int, float]:
    """env_step -> mean_return of a run's eval.csv ({} where there is none yet)."""
    path = Path(run_dir) / EVAL_NAME
    return {r["env_step"]: r["mean_return"] for r in read_eval(path)} if path.is_file() else {}


# ---- the record of one run through its life --------------------------------------------------------------------------

# The record files a checkpoint vouches for: their bytes when it was written (the CSVs then grow past them).
DIGESTED_RECORDS = (CONFIG_NAME, EVAL_NAME, TRAIN_NAME)


def record_digests(run_dir: Path) -> dict[str, dict]:
    """{file: {bytes, sha256}} of the run's config.yaml, eval.csv and train.csv as they stand (kept in each
    checkpoint, so a resume can tell a damaged record from the one the checkpoint continues)."""
    digests = {}
    for name in DIGESTED_RECORDS:
        path = Path(run_dir) / name
        data = path.read_bytes() if path.exists() else b""  # not written yet: 0 bytes
        digests[name] = {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    return digests


def check_record_digests(run_dir: Path, digests: dict[str, dict] | None, env_step: int) -> None:
    """Each record file must begin with the bytes the checkpoint (at `env_step`) recorded; config.yaml must be
    them. ValueError naming the file otherwise."""
    for name, want in (digests or {}).items():
        path = Path(run_dir) / name
        data = path.read_bytes() if path.exists() else b""
        whole = name == CONFIG_NAME
        if len(data) < want["bytes"] or (whole and len(data) != want["bytes"]):
            problem = f"holds {len(data)} bytes, the checkpoint at env step {env_step} recorded {want['bytes']}"
        elif hashlib.sha256(data[:want["bytes"]]).hexdigest() != want["sha256"]:
            problem = f"differs from what the checkpoint at env step {env_step} recorded (sha256)"
        else:
            continue
        raise ValueError(f"{name}: {path} {problem}: it is damaged. Nothing was changed: restore it, or move the "
                         "run dir aside to start again")


def check_finished_digests(run_dir: Path, meta: dict, names=(EVAL_NAME, TRAIN_NAME)) -> None:
    """A finished run's record files must be what meta.json's `records` (written as it finished) says; ValueError
    naming the first that is not. Runs finished before the digests existed pass. config.yaml is left out by
    default: landing in results/ rewrites its paths."""
    for name in names:
        want = (meta.get("records") or {}).get(name)
        if want is None:
            continue
        path = Path(run_dir) / name
        data = path.read_bytes() if path.exists() else b""
        if len(data) != want["bytes"] or hashlib.sha256(data).hexdigest() != want["sha256"]:
            raise ValueError(f"{name}: {len(data)} bytes that differ from what meta.json recorded as the run "
                             f"finished ({want['bytes']} bytes, sha256): damaged")


def read_torch_file(path: Path, map_location=None):
    """torch.load of a checkpoint after checking every member's CRC-32 (torch.save writes a zip with them, and
    torch.load does not check them: a flipped bit would load as other weights). ValueError naming the file."""
    try:
        with zipfile.ZipFile(path) as archive:
            bad = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ValueError(f"{path} is not a whole checkpoint ({type(exc).__name__}: {exc})") from None
    if bad is not None:
        raise ValueError(f"{path} is damaged: {bad} does not match its CRC-32")
    import torch  # here alone: the analysis reads records without torch

    return torch.load(path, map_location=map_location, weights_only=False)


META_SEAL = "meta_sha256"  # meta.json's digest of its own other fields: a flipped bit that keeps it JSON shows


def _meta_digest(body: dict) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=str).encode()).hexdigest()


def sealed_meta_text(meta: dict) -> str:
    """meta.json's text: its fields and their digest (`meta_sha256`, checked by `read_meta`)."""
    body = {k: v for k, v in meta.items() if k != META_SEAL}
    return json.dumps({**body, META_SEAL: _meta_digest(body)}, indent=2, default=str) + "\n"


def read_meta(path: Path) -> dict:
    """meta.json as a dict; ValueError saying what is wrong with it (not JSON, not an object, or fields that no
    longer match its own digest; files written before the digest existed carry none and pass)."""
    try:
        meta = json.loads(Path(path).read_text())
    except (ValueError, UnicodeDecodeError) as err:
        raise ValueError(f"meta.json is not valid JSON: {err}") from None
    if not isinstance(meta, dict):
        raise ValueError("meta.json is not a JSON object")
    if META_SEAL in meta and meta[META_SEAL] != _meta_digest({k: v for k, v in meta.items() if k != META_SEAL}):
        raise ValueError(f"meta.json is damaged: its fields do not match its own digest ({META_SEAL})")
    return meta


def check_meta(meta: dict) -> dict:
    """The fields a finished or running run's meta.json must hold to be averaged into a table."""
    for key, kind in (("task", str), ("method", str), ("seed", int), ("env_steps", int), ("status", str)):
        if key not in meta or meta[key] is None:
            raise ValueError(f"meta.json missing field '{key}'")
        if not isinstance(meta[key], kind) or isinstance(meta[key], bool):
            raise ValueError(f"meta.json field '{key}' is not {kind.__name__}: {meta[key]!r}")
    if meta["status"] not in STATUSES:
        raise ValueError(f"meta.json field 'status' is {meta['status']!r}, expected one of {', '.join(STATUSES)}")
    if meta["env_steps"] <= 0:
        raise ValueError(f"meta.json field 'env_steps' must be positive: {meta['env_steps']}")
    return meta


class CSVLog:
    """Append-only CSV with a fixed header; on resume, rows past the checkpoint are dropped
    (the resumed run recomputes them), so each step appears exactly once."""

    def __init__(self, path: Path, fields: list[str] | None = None):
        self.path = path
        self.fields = fields

    def truncate_to(self, nbytes: int) -> None:
        """Keep the first `nbytes`, what the checkpoint resumed from recorded (`record_digests`): every row written
        after it goes, including a row of the checkpoint's own env step logged by the update that followed it."""
        if not self.path.exists():
            return
        if self.path.stat().st_size > nbytes:
            os.truncate(self.path, nbytes)
        with open(self.path, newline="") as f:
            self.fields = next(csv.reader(f), None) or self.fields  # empty now: the header comes with the next row

    def write(self, row: dict) -> None:
        new = not self.path.exists() or self.path.stat().st_size == 0
        if self.fields is None:
            self.fields = list(row)
        size = 0 if new else self.path.stat().st_size
        try:
            with open(self.path, "a", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
                if new:
                    writer.writeheader()
                writer.writerow(row)
                f.flush()
        except OSError as exc:  # no part of a row stays behind (a full disk, a quota)
            if self.path.exists():
                os.truncate(self.path, size)
            if exc.errno in DISK_FULL_ERRNOS:
                raise DiskFull(self.path) from exc
            raise


# What a segment of meta.json "segments" takes from the launching process's facts (ccfdm.harness.runtime.base_meta).
SEGMENT_PROCESS_FIELDS = ("commit", "dirty", "host", "cpu_platform")


class RunRecord:
    """The records of one run directory, and their one owner: the trainer tells it what happened (`start`,
    `begin_segment`, `save_checkpoint`, `log_eval`, `log_train`, `finish`, `fail`, `interrupt`, `prune`) and asks it
    what a resume needs (`check_config`, `load_checkpoint`, `rewind_to`); it writes config.yaml, meta.json, the CSV
    logs and the checkpoint. meta.json is rewritten atomically on every change."""

    def __init__(self, run_dir: str | os.PathLike):
        self.dir = Path(run_dir)
        self.meta_path = self.dir / META_NAME
        self.config_path = self.dir / CONFIG_NAME
        self.checkpoint_dir = self.dir / CHECKPOINT_DIR
        self.checkpoint_path = self.checkpoint_dir / CHECKPOINT_NAME
        self.replay_dir = self.checkpoint_dir / REPLAY_DIR
        self.eval = CSVLog(self.dir / EVAL_NAME, EVAL_FIELDS)
        self.train = CSVLog(self.dir / TRAIN_NAME)
        self.segments: list[dict] = []  # meta.json "segments": commit, host and env-step span of each launch
        self.meta: dict = {}
        if self.meta_path.exists():
            try:
                self.meta = read_meta(self.meta_path)
            except ValueError as err:
                reason = str(err).removeprefix("meta.json is ")  # the path already names the file
                raise ValueError(f"{self.meta_path}: {reason}; "
                                 "nothing was changed: repair or remove the run dir") from None

    def exists(self) -> bool:
        return self.meta_path.exists()

    def finished(self) -> bool:
        return self.meta.get("status") == "finished"

    def check_config(self, fingerprint: str) -> None:
        """ValueError where the run dir holds a run of another config than the one whose fingerprint is
        `fingerprint`: a run dir holds one run, and nothing in it is changed."""
        old = self.meta.get("config_fingerprint")
        if old is not None and old != fingerprint:
            raise ValueError(f"run_dir: {self.dir} holds a run with a different config (fingerprint {old}, this one "
                             f"{fingerprint}); nothing was changed. Choose another run_dir.")

    @property
    def stop_path(self) -> Path:
        return self.dir / STOP_NAME

    def write_meta(self, **updates) -> None:
        self.meta.update(updates)
        self.dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.meta_path, sealed_meta_text(self.meta))

    # ---- a run's life ---------------------------------------------------------------------------
    def start(self, config_text: str, identity: dict) -> None:
        """A new run: its directory, its resolved config and its first meta.json (`identity`: what the run is),
        status "running"."""
        self.dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.config_path, config_text)
        self.write_meta(**identity, status="running", start_time=now_iso(), end_time=None, failure=None)

    def begin_segment(self, env_step: int, resumed: bool, process: dict, settings: dict) -> None:
        """This launch's segment, from `env_step`, after those whose work the checkpoint kept (a resumed run lists
        several), with the process's facts and the settings it trains with (`settings["threads"]` among them)."""
        kept = [s for s in self.meta.get("segments", []) if s["env_steps"][0] < env_step] if resumed else []
        segment = {**{k: process[k] for k in SEGMENT_PROCESS_FIELDS}, "threads": settings["threads"],
                   "start": now_iso(), "end": None, "env_steps": [env_step, env_step]}
        self.segments = [*kept, segment]
        self.write_meta(**process, status="running", failure=None, segments=self.segments, **settings,
                        resumed_at_env_step=env_step if resumed else None)

    def end_segment_at(self, env_step: int) -> None:
        """A checkpoint at `env_step`: this launch's segment reaches it (nothing before a segment began)."""
        if self.segments:
            self.segments[-1].update(end=now_iso(), env_steps=[self.segments[-1]["env_steps"][0], env_step])
            self.write_meta(segments=self.segments)

    def finish(self, wall_time_s: float, final_eval: float) -> None:
        """The run reached its budget: its final fields and the digests of the record files it ends with."""
        self.write_meta(status="finished", end_time=now_iso(), wall_time_s=round(wall_time_s, 1),
                        final_eval=final_eval, records=self.digests())

    def fail(self, failure: dict) -> None:
        """The run failed (`failure`: where and what); a run no longer running keeps its record."""
        self._end("failed", failure)

    def interrupt(self, failure: dict) -> None:
        """The run stopped before its budget (a signal, a stop asked for, a full disk); the same command resumes it."""
        self._end("interrupted", failure)

    def prune(self, failure: dict) -> None:
        """The run's caller stopped it early on its own decision (an Optuna pruner)."""
        self._end("pruned", failure)

    def prune_unfinished(self) -> None:
        """A run its study prunes from the evaluations it has already written (it is not running): "pruned",
        unless it finished."""
        if self.exists() and self.meta.get("status") != "finished":
            self.write_meta(status="pruned")

    def _end(self, status: str, failure: dict) -> None:
        if self.exists() and self.meta.get("status") == "running":
            self.write_meta(status=status, end_time=now_iso(), failure=failure)

    # ---- the CSV logs ---------------------------------------------------------------------------
    def log_eval(self, row: dict) -> None:
        """An evaluation's row of eval.csv."""
        self.eval.write(row)

    def log_train(self, row: dict) -> None:
        """A row of train.csv: the means of the updates since the previous one."""
        self.train.write(row)

    # ---- the checkpoint -------------------------------------------------------------------------
    def save_checkpoint(self, state: dict) -> None:
        """A training state (its `counters` hold its env step) into checkpoints/latest.pt, atomically: a kill leaves
        the old checkpoint or the new one. It carries the digests of the record files as they stand, which a resume
        checks them against; this launch's segment then reaches the state's env step."""
        import torch  # here alone: the analysis reads records without torch

        state = {**state, "records": self.digests()}

        def write(f):
            torch.save(state, f)
            faults.hit("checkpoint.write")  # the bytes written, not yet renamed in (make soak kills here)

        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        atomic_write(self.checkpoint_path, write)
        self.end_segment_at(state["counters"]["env_step"])

    def load_checkpoint(self, fingerprint: str, map_location=None) -> dict:
        """The training state of checkpoints/latest.pt, checked before anything changes: whole (every member's
        CRC-32), of the config whose fingerprint is `fingerprint`, and with the record files still what it vouched
        for. ValueError naming the file otherwise. `rewind_to` cuts the logs back to it once the state is loaded."""
        path = self.checkpoint_path
        try:
            state = read_torch_file(path, map_location=map_location)
        except Exception as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(f"checkpoint: {path} is corrupt or unreadable ({type(exc).__name__}: {reason}). "
                             "Nothing was deleted; move it aside to start the run again, or restore it.") from None
        if state.get("fingerprint") != fingerprint:
            raise ValueError(f"checkpoint: {path} belongs to another config")
        if "records" not in state or "metric_window" not in state:
            raise ValueError(f"checkpoint: {path} was written by an earlier suite, without the record digests or the "
                             "metric window that an exact resume needs; move the run dir aside to train it again")
        self.check_against(state["records"], state["counters"]["env_step"])
        return state

    # ---- resuming from a checkpoint -------------------------------------------------------------
    def digests(self) -> dict[str, dict]:
        """The record files' sizes and digests as they stand: what a checkpoint vouches for."""
        return record_digests(self.dir)

    def check_against(self, digests: dict[str, dict], env_step: int) -> None:
        """ValueError naming a record file that is not what the checkpoint at `env_step` vouched for."""
        check_record_digests(self.dir, digests, env_step)

    def rewind_to(self, digests: dict[str, dict]) -> None:
        """The CSV logs cut back to what the checkpoint vouched for: a resumed run recomputes the rows after it."""
        for log in (self.eval, self.train):
            log.truncate_to(digests[log.path.name]["bytes"])

    def stop_asked(self) -> bool:
        return self.stop_path.exists()

    def clear_stop(self) -> None:
        self.stop_path.unlink(missing_ok=True)

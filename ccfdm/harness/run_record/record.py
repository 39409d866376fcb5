"""A run's record as the trainer writes it: `RunRecord`, the one writer of a run directory's records through the
run's life (config.yaml, meta.json rewritten atomically on every change, the CSV logs), meta.json sealed by a digest
of its own fields, and the digests of the record files that a checkpoint and a finished run vouch for: what tells a
damaged record from a good one. The layout: ccfdm.harness.run_record.layout. Standard library only."""

from __future__ import annotations

import csv
import hashlib
import json
import os
from pathlib import Path

from ccfdm.harness.provenance import now_iso
from ccfdm.harness.run_record.disk import DISK_FULL_ERRNOS, DiskFull, atomic_write_text
from ccfdm.harness.run_record.layout import (
    CHECKPOINT_DIR,
    CHECKPOINT_NAME,
    CONFIG_NAME,
    EVAL_NAME,
    META_NAME,
    REPLAY_DIR,
    STATUSES,
    STOP_NAME,
    TRAIN_NAME,
)
from ccfdm.harness.run_record.logs import EVAL_FIELDS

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
    """The records of one run directory, and the one writer of them: the trainer tells it what happened (`start`,
    `begin_segment`, `end_segment_at`, `log_eval`, `log_train`, `finish`, `fail`, `interrupt`, `prune`) and it
    writes config.yaml, meta.json and the CSV logs. meta.json is rewritten atomically on every change."""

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

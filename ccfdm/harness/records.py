"""Run records: the layout of a run directory, and the one reader and writer of its small files.

Standard library only, so that the trainer, the sweeps and the analysis share it (checkpoints, which
need torch, are ccfdm.harness.checkpoints).

    <run_dir>/config.yaml          the resolved config (Hydra/OmegaConf)
    <run_dir>/meta.json            provenance and status (running / finished / failed / pruned)
    <run_dir>/eval.csv             env_step, agent_step, mean_return, std_return, episode_returns, wall_time_s
    <run_dir>/train.csv            losses, temperature, entropy, steps/s, and what an agent adds
    <run_dir>/checkpoints/         latest.pt + replay chunks (git-ignored; large)
    <run_dir>/tensorboard/         TensorBoard events, a view of the CSVs (git-ignored; ccfdm.harness.board)

The small records are what gets committed to results/; checkpoints are not.
"""

from __future__ import annotations

import csv
import datetime as dt
import errno
import hashlib
import io
import json
import math
import os
import re
import shutil
import subprocess
from pathlib import Path

from ccfdm.harness.protocol import budget_label

# The project root (the checkout): git provenance and the portable form of recorded paths.
PROJECT_ROOT = Path(__file__).resolve().parents[2]

# The files of a run directory (see the module docstring) and what they hold.
CONFIG_NAME, META_NAME, EVAL_NAME, TRAIN_NAME = "config.yaml", "meta.json", "eval.csv", "train.csv"
CHECKPOINT_DIR, CHECKPOINT_NAME, REPLAY_DIR = "checkpoints", "latest.pt", "replay"
STOP_NAME = "STOP"  # <run_dir>/STOP: the running trainer checkpoints at its next episode end and exits
FINAL_AGENT_NAME = "final_agent.pt"  # a finished campaign run's networks (no replay)
GENERALIZATION_CSV, GENERALIZATION_JSON = "generalization.csv", "generalization.json"  # by ccfdm.generalize
GENERALIZATION_NAMES = (GENERALIZATION_CSV, GENERALIZATION_JSON)
# What results/ commits of a run (never checkpoints or replay).
SMALL_RECORDS = (CONFIG_NAME, META_NAME, EVAL_NAME, TRAIN_NAME, *GENERALIZATION_NAMES)
STATUSES = ("running", "finished", "failed", "pruned", "interrupted")  # meta.json "status"
EVAL_FIELDS = ["env_step", "agent_step", "mean_return", "std_return", "episode_returns", "wall_time_s"]
NUMERIC_EVAL_FIELDS = ("env_step", "agent_step", "mean_return", "std_return", "wall_time_s")
# Keys that may differ between two launches of the same run without changing what it computes.
BOOKKEEPING_KEYS = ("run_dir", "device", "train.progress", "train.replay_device", "train.rerun_eval", "train.rerun_eval_hook",
                    "train.tensorboard",
                    "optuna",
                    "compute.tf32", "compute.compile", "compute.threads")


def run_dir_for(runs_root, task: str, method: str, env_steps: int, seed: int) -> str:
    """The one layout of run directories: <runs_root>/<task>/<method>/<budget>/seed<k> (budget as 100k, 500k), the
    trainer's default run_dir (under results/runs) and every sweep's. A run dir holds one run: the same command
    resumes it, another config is refused there."""
    return str(Path(str(runs_root)) / task / method / budget_label(int(env_steps)) / f"seed{seed}")


def now_iso() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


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


def git_state() -> dict:
    """The checkout's commit and whether its code differs from it (`dirty`)."""
    root = PROJECT_ROOT

    def git(*args):
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)

    try:
        commit = git("rev-parse", "HEAD")
        if commit.returncode != 0:
            return {"commit": None, "dirty": None}
        # dirty: the code differs from the commit; records, generated pages and docs (results/, docs/, *.md), which
        # no run reads, do not count (a harvest rewrites results/ before the campaign's runs start)
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".", ":!results", ":!docs", ":!*.md")
        return {"commit": commit.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def config_fingerprint(cfg_dict: dict) -> str:
    """Hash of what the run computes: the resolved config without seed and bookkeeping keys."""
    flat = dict(_flatten(cfg_dict))
    for key in list(flat):
        if key == "seed" or any(key == b or key.startswith(b + ".") for b in BOOKKEEPING_KEYS):
            del flat[key]
    return hashlib.sha256(json.dumps(flat, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _flatten(d: dict, prefix: str = ""):
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flatten(v, key + ".")
        else:
            yield key, v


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

    def truncate_after(self, env_step: int) -> None:
        """Drop rows past `env_step` (checkpoints written before they recorded their bytes)."""
        if not self.path.exists():
            return
        with open(self.path, newline="") as f:
            rows = list(csv.DictReader(f))
            fields = rows[0].keys() if rows else None
        if fields is None:
            return
        self.fields = list(fields)
        keep = []
        for line, r in enumerate(rows, 2):
            try:
                step = int(float(r["env_step"]))
            except (KeyError, TypeError, ValueError):
                raise ValueError(f"{self.path}: line {line} has no numeric env_step ({r.get('env_step')!r}); "
                                 "the file is corrupt. Nothing was changed: repair or remove the run dir") from None
            if step <= env_step:
                keep.append(r)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=self.fields)
        writer.writeheader()
        writer.writerows(keep)
        atomic_write_text(self.path, buf.getvalue())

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


class RunRecord:
    """The files of one run directory; meta.json is rewritten atomically on every change."""

    def __init__(self, run_dir: str | os.PathLike):
        self.dir = Path(run_dir)
        self.meta_path = self.dir / META_NAME
        self.config_path = self.dir / CONFIG_NAME
        self.checkpoint_dir = self.dir / CHECKPOINT_DIR
        self.checkpoint_path = self.checkpoint_dir / CHECKPOINT_NAME
        self.replay_dir = self.checkpoint_dir / REPLAY_DIR
        self.eval = CSVLog(self.dir / EVAL_NAME, EVAL_FIELDS)
        self.train = CSVLog(self.dir / TRAIN_NAME)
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
    them. ValueError naming the file otherwise. Checkpoints written before digests existed pass."""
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


def portable_argv(argv: list[str]) -> list[str]:
    """The command line with this checkout's absolute paths made relative to the project root."""
    root = str(PROJECT_ROOT)
    return [a.replace(root + os.sep, "").replace(root, ".") for a in argv]


# ---- reading run records: the trainer, the sweeps and the analysis ------------------------------
class EvalFormatError(ValueError):
    """An eval.csv that cannot be trusted (truncated, missing columns, non-numeric, duplicates)."""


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


def find_runs(root: Path) -> list[Path]:
    """Every run directory below `root` (a folder holding meta.json, not inside a checkpoint folder), sorted."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(m.parent for m in root.rglob(META_NAME) if CHECKPOINT_DIR not in m.relative_to(root).parts)


def run_threads(meta: dict) -> int | None:
    """The CPU thread count a run trained at: meta.json's `threads`, else the count its `device` names
    ("cpu (x86_64, 2 cores, 2 threads)", runs recorded before the field); None for GPU runs or unknown."""
    if isinstance(meta.get("threads"), int):
        return meta["threads"]
    found = re.search(r"(\d+) threads\)", str(meta.get("device") or ""))
    return int(found.group(1)) if found else None


DIRTY_MARK = " (dirty)"  # after a commit in `training_commits`: some segment ran from a tree whose code differed


def _launches_with(meta: dict, key: str) -> list[dict]:
    """The segments of meta.json that record `key`, in order; else meta.json itself if it does (runs recorded
    before segments), else none."""
    found = [s for s in meta.get("segments") or [] if isinstance(s, dict) and s.get(key)]
    return found or ([meta] if meta.get(key) else [])


def training_commits(meta: dict) -> str:
    """The commits a run trained under, in order, ';'-joined (meta.json segments; else its one commit); a commit
    that some segment ran from a tree whose code differed from it (`dirty`) is marked with DIRTY_MARK."""
    commits: dict[str, bool] = {}
    for launch in _launches_with(meta, "commit"):
        commit = str(launch["commit"])[:10]
        commits[commit] = commits.get(commit, False) or bool(launch.get("dirty"))
    return ";".join(c + (DIRTY_MARK if dirty else "") for c, dirty in commits.items())


def training_platforms(meta: dict) -> str:
    """The CPU platforms a run trained on (`cpu_platform`: vendor, vector ISA, torch), in order, ';'-joined over
    its segments (else meta.json's own); '' where none is recorded (runs from before the field)."""
    return ";".join(dict.fromkeys(str(launch["cpu_platform"]) for launch in _launches_with(meta, "cpu_platform")))

"""meta.json, sealed by a digest of its own fields, and the digests of the record files that a checkpoint and a
finished run vouch for: what tells a damaged record from a good one. Standard library only."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from ccfdm.harness.run_layout import CONFIG_NAME, EVAL_NAME, STATUSES, TRAIN_NAME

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

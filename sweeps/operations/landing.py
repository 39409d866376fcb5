"""The one writer of a run's small records into results/runs: what the campaign's harvest, a GPU window's packing
and the import of its archives share.

    files = portable_records(run_dir, "results/runs/<task>/<method>/<budget>/seed<k>")   # {name: bytes}
    land(target, files)   # "new", "updated", "unchanged" or "other run" (never overwritten)

Records are portable: the paths of the run's own directory, of this checkout, of the suite's cache and of a scratch
folder are replaced by paths relative to the project root (or a named placeholder), so a committed record names no
machine.
"""

from __future__ import annotations

import json
from pathlib import Path

from ccfdm.harness.compute import cache_dir
from ccfdm.harness.provenance import PROJECT_ROOT
from ccfdm.harness.run_record import (
    BINARY_RECORDS,
    DIGESTED_RECORDS,
    META_NAME,
    META_SEAL,
    SMALL_RECORDS,
    check_finished_digests,
    read_meta,
    sealed_meta_text,
)

RESULTS_RUNS = PROJECT_ROOT / "results" / "runs"  # where finished runs' records are committed
SCRATCH_PLACEHOLDER = "<window scratch>"
CACHE_PLACEHOLDER = "<cache dir>"  # e.g. where the measured conv compute choice is kept (conv_compute_source)


def portable(text: str, run_dir: Path, target_rel: str, scratch: Path | None = None) -> str:
    """Paths of the run's directory and of this checkout replaced by paths relative to the project root, a scratch
    folder's and the suite's cache dir's by placeholders; the most specific first (a campaign's store, or a
    window's scratch, may lie under the cache)."""
    text = text.replace(str(run_dir), target_rel)
    if scratch is not None:
        text = text.replace(str(scratch), SCRATCH_PLACEHOLDER)
    return text.replace(str(PROJECT_ROOT) + "/", "").replace(str(cache_dir()), CACHE_PLACEHOLDER)


def portable_records(run_dir: Path, target_rel: str, scratch: Path | None = None) -> dict[str, bytes]:
    """The run's small records (those it has; its final recording as it is) as the project will hold them at
    `target_rel`. A finished run whose record files differ from the digests its meta.json recorded raises
    ValueError naming the file."""
    meta_path = Path(run_dir) / META_NAME
    meta = read_meta(meta_path) if meta_path.exists() else None  # its own digest checked
    if meta is not None:
        check_finished_digests(run_dir, meta, DIGESTED_RECORDS)
    files = {}
    for name in SMALL_RECORDS:
        src = Path(run_dir) / name
        if src.exists():
            # Bytes decoded as they are: reading in text mode would turn the CSV module's CRLF rows into LF, and the
            # records would no longer be those whose digests meta.json keeps.
            text = portable(src.read_bytes().decode(), Path(run_dir), target_rel, scratch)
            if name == META_NAME and META_SEAL in meta:  # its paths changed: sealed again, as the project holds it
                text = sealed_meta_text(json.loads(text))
            files[name] = text.encode()
    for name in BINARY_RECORDS:
        if (Path(run_dir) / name).exists():
            files[name] = (Path(run_dir) / name).read_bytes()
    return files


def same_run(a: dict, b: dict) -> bool:
    """Two meta.json of one run: the same config fingerprint and start time."""
    return a.get("config_fingerprint") == b.get("config_fingerprint") and a.get("start_time") == b.get("start_time")


def land(target: Path, files: dict[str, bytes]) -> str:
    """Write a run's records into `target`: "new" where it holds no run, "updated" or "unchanged" where it holds the
    same run (only records made after it finished, e.g. generalization, can differ), and "other run", writing
    nothing, where it holds another."""
    meta_path = target / META_NAME
    if meta_path.exists():
        if not same_run(json.loads(meta_path.read_text()), json.loads(files[META_NAME])):
            return "other run"
        changed = [n for n, data in files.items() if not (target / n).exists() or (target / n).read_bytes() != data]
        for name in changed:
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            (target / name).write_bytes(files[name])
        return "updated" if changed else "unchanged"
    target.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        if name != META_NAME:
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            (target / name).write_bytes(data)
    (target / META_NAME).write_bytes(files[META_NAME])  # last: a run dir with meta.json is complete
    return "new"

"""What a run records of where it came from: the checkout's git state, the fingerprint of what it computes, a
portable command line, and the commits, CPU platforms and thread counts its segments trained under. Standard
library only."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import re
import subprocess
from pathlib import Path

# The project root (the checkout): git provenance and the portable form of recorded paths.
PROJECT_ROOT = Path(__file__).resolve().parents[2]

# Keys that may differ between two launches of the same run without changing what it computes.
BOOKKEEPING_KEYS = ("run_dir", "device", "train.progress", "train.replay_device",
                    "train.checkpoint_every_minutes", "train.rerun_eval",
                    "train.rerun_eval_hook", "train.tensorboard", "logger",
                    "optuna",
                    "compute.tf32", "compute.compile", "compute.threads")


def now_iso() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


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


def fingerprinted_settings(cfg_dict: dict) -> dict:
    """What the run computes: the resolved config's settings, flattened ('agent.lr': 0.001), without seed and
    bookkeeping keys."""
    flat = dict(_flatten(cfg_dict))
    return {key: v for key, v in flat.items()
            if key != "seed" and not any(key == b or key.startswith(b + ".") for b in BOOKKEEPING_KEYS)}


def config_fingerprint(cfg_dict: dict) -> str:
    """Hash of what the run computes: its fingerprinted settings."""
    return hashlib.sha256(json.dumps(fingerprinted_settings(cfg_dict), sort_keys=True, default=str)
                          .encode()).hexdigest()[:16]


def same_settings_where_both_have_them(run_cfg: dict, cfg_dict: dict) -> bool:
    """Whether a run's recorded config computes what `cfg_dict` does, with a setting that only one of them has not
    held against the run: added after it trained (its behaviour the default), or left out since (a setting that
    has no effect in that combination, as an ablation leaves it out). The rule of the method labels' drift."""
    ran, now = fingerprinted_settings(run_cfg), fingerprinted_settings(cfg_dict)
    return all(json.dumps(ran[k], default=str) == json.dumps(now[k], default=str) for k in ran.keys() & now.keys())


def _flatten(d: dict, prefix: str = ""):
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flatten(v, key + ".")
        else:
            yield key, v


def portable_argv(argv: list[str]) -> list[str]:
    """The command line with this checkout's absolute paths made relative to the project root."""
    root = str(PROJECT_ROOT)
    return [a.replace(root + os.sep, "").replace(root, ".") for a in argv]


def run_threads(meta: dict) -> int | None:
    """The CPU thread count a run trained at: meta.json's `threads`, else the count its `device` names
    ("cpu (x86_64, 2 cores, 2 threads)", runs recorded before the field); None for GPU runs or unknown."""
    if isinstance(meta.get("threads"), int):
        return meta["threads"]
    found = re.search(r"(\d+) threads\)", str(meta.get("device") or ""))
    return int(found.group(1)) if found else None


def thread_hours(meta: dict) -> float | None:
    """The CPU thread-hours a run's kept work took: over its segments, the wall time from each launch to its last
    checkpoint times that launch's threads (work after a last checkpoint, trained again on resume, is not
    counted; a segment recorded before segments held their threads takes the run's); None without timed
    segments (a GPU run counts its CPU threads too)."""
    total, timed = 0.0, False
    for segment in meta.get("segments") or []:
        threads = segment.get("threads") or run_threads(meta) if isinstance(segment, dict) else None
        if not threads or not (segment.get("start") and segment.get("end")):
            continue
        start, end = (dt.datetime.fromisoformat(segment[k]) for k in ("start", "end"))
        total += max((end - start).total_seconds(), 0.0) * int(threads)
        timed = True
    return total / 3600 if timed else None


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

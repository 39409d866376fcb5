"""Run records: the run directory, meta.json, CSV logs and atomic checkpoints.

    <run_dir>/config.yaml          the resolved config (Hydra/OmegaConf)
    <run_dir>/meta.json            provenance and status (running / finished / failed / pruned)
    <run_dir>/eval.csv             env_step, agent_step, mean_return, std_return, episode_returns, wall_time_s
    <run_dir>/train.csv            losses, temperature, entropy, steps/s, and what an agent adds
    <run_dir>/checkpoints/         latest.pt + replay chunks (git-ignored; large)

The small records are what gets committed to results/; checkpoints are not.
"""

from __future__ import annotations

import csv
import datetime as dt
import hashlib
import io
import json
import os
import platform
import socket
import subprocess
import sys
from pathlib import Path

import torch

EVAL_FIELDS = ["env_step", "agent_step", "mean_return", "std_return", "episode_returns", "wall_time_s"]
# Keys that may differ between two launches of the same run without changing what it computes.
BOOKKEEPING_KEYS = ("run_dir", "device", "train.progress", "train.replay_device", "train.rerun_eval", "optuna",
                    "compute.tf32", "compute.compile")


def now_iso() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def git_state() -> dict:
    root = Path(__file__).resolve().parents[1]

    def git(*args):
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10)

    try:
        commit = git("rev-parse", "HEAD")
        if commit.returncode != 0:
            return {"commit": None, "dirty": None}
        dirty = git("status", "--porcelain", "--untracked-files=no")
        return {"commit": commit.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def library_versions() -> dict:
    import dm_control
    import mujoco
    import numpy

    try:
        from importlib.metadata import version

        dmc = version("dm-control")
    except Exception:
        dmc = getattr(dm_control, "__version__", "unknown")
    return {
        "python": platform.python_version(),
        "torch": torch.__version__,
        "mujoco": mujoco.__version__,
        "dm_control": dmc,
        "numpy": numpy.__version__,
    }


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores, {torch.get_num_threads()} threads)"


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

    def truncate_after(self, env_step: int) -> None:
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
        with open(self.path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow(row)
            f.flush()


class RunRecord:
    """The files of one run directory; meta.json is rewritten atomically on every change."""

    def __init__(self, run_dir: str | os.PathLike):
        self.dir = Path(run_dir)
        self.meta_path = self.dir / "meta.json"
        self.config_path = self.dir / "config.yaml"
        self.checkpoint_dir = self.dir / "checkpoints"
        self.checkpoint_path = self.checkpoint_dir / "latest.pt"
        self.replay_dir = self.checkpoint_dir / "replay"
        self.eval = CSVLog(self.dir / "eval.csv", EVAL_FIELDS)
        self.train = CSVLog(self.dir / "train.csv")
        self.meta: dict = {}
        if self.meta_path.exists():
            try:
                self.meta = json.loads(self.meta_path.read_text())
            except (ValueError, UnicodeDecodeError) as err:
                raise ValueError(f"{self.meta_path}: not valid JSON ({err}); nothing was changed: repair or remove "
                                 "the run dir") from None
            if not isinstance(self.meta, dict):
                raise ValueError(f"{self.meta_path}: not a JSON object; nothing was changed")

    def exists(self) -> bool:
        return self.meta_path.exists()

    def write_meta(self, **updates) -> None:
        self.meta.update(updates)
        self.dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.meta_path, json.dumps(self.meta, indent=2, default=str) + "\n")

    # ---- checkpoints ---------------------------------------------------------------------------
    def save_checkpoint(self, state: dict) -> None:
        """torch.save to a temporary file, fsync, then rename: a kill leaves the old or the new one."""
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.checkpoint_path.with_name("latest.pt.tmp")
        with open(tmp, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.checkpoint_path)

    def load_checkpoint(self, map_location=None) -> dict:
        try:
            return torch.load(self.checkpoint_path, map_location=map_location, weights_only=False)
        except Exception as exc:
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ValueError(
                f"checkpoint: {self.checkpoint_path} is corrupt or unreadable ({type(exc).__name__}: {reason}). "
                "Nothing was deleted; move it aside to start the run again, or restore it."
            ) from None


def base_meta(device: torch.device) -> dict:
    """Provenance of this process: code version, library versions, device, host, command line."""
    return {
        **git_state(),
        "versions": library_versions(),
        "device": device_name(device),
        "host": socket.gethostname(),
        "argv": portable_argv(sys.argv),
    }


def portable_argv(argv: list[str]) -> list[str]:
    """The command line with this checkout's absolute paths made relative to the project root."""
    root = str(Path(__file__).resolve().parents[1])
    return [a.replace(root + os.sep, "").replace(root, ".") for a in argv]

"""Installs that repeat: the lock file is the tested environment, and the licence is the one pyproject names."""

import re
import tomllib
from importlib.metadata import PackageNotFoundError, distributions, version
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_lock_pins_what_is_installed():
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, _, pinned = line.partition("==")
            assert pinned, f"constraints.txt: {line!r} is not name==version"
            pins[name] = pinned
    assert "torch" not in pins, "torch is pinned by TORCH_VERSION (CPU build here, CUDA build on GPU boxes)"
    for name in ("dm-control", "mujoco", "hydra-core", "optuna", "rerun-sdk", "pandas"):
        assert any(re.sub(r"[-_.]+", "-", n).lower() == name for n in pins), f"{name} is not locked"
    stale = {}
    for name, pinned in pins.items():
        try:
            installed = version(name)
        except PackageNotFoundError:
            # The lock also pins the optional extras CI installs (wandb, dashboard, browser); a pin that is absent
            # is fine only where nothing installed requires it.
            if normalized(name) in required_by_installed():
                stale[name] = (pinned, None)
            continue
        if installed != pinned:
            stale[name] = (pinned, installed)
    assert not stale, f"constraints.txt differs from the tested environment (pinned, installed): {stale}; `make lock`"


def normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def required_by_installed() -> set[str]:
    """The names every installed distribution requires unconditionally (markers with `extra` left out)."""
    names = set()
    for dist in distributions():
        for req in dist.requires or []:
            if "extra" not in req.partition(";")[2]:
                names.add(normalized(re.split(r"[\s;<>=!~\[(]", req, maxsplit=1)[0]))
    return names


def test_licence_file_matches_pyproject():
    licence = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["license"]
    assert licence == "MIT" and (ROOT / "LICENSE").read_text().startswith("MIT License")

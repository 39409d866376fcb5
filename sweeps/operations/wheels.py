"""The offline-install wheels shared by the device bundle and the wheelhouse: the platform tags a wheel must carry
to run on the target machines, and this project's own wheel."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from ccfdm.harness.provenance import PROJECT_ROOT

PROJECT_PACKAGES = ("ccfdm", "baselines", "sweeps", "analysis")
OLDEST_GLIBC = "2.28"  # the oldest glibc of the machines the wheels must run on (CUDA images: 2.28 and newer)


def platform_tags(glibc: str = OLDEST_GLIBC) -> tuple[str, ...]:
    """pip's --platform tags of the x86_64 Linux wheels that run on every glibc from `glibc` up: the one list of
    the device bundle (which targets the lent machines' image, OLDEST_GLIBC) and the wheelhouse (whose `--glibc`
    raises or lowers the floor)."""
    major, minor = (int(x) for x in glibc.split("."))
    if major != 2 or minor < 17:
        raise ValueError(f"--glibc: {glibc!r}: wheels are manylinux, glibc 2.17 or newer")
    return (*(f"manylinux_2_{m}_x86_64" for m in range(minor, 16, -1)), "manylinux2014_x86_64", "manylinux1_x86_64",
            "linux_x86_64", "any")


def pip(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True, cwd=cwd)


def build_project_wheel(out_dir: Path, isolated: bool = False) -> Path:
    """This project as a wheel, built from a clean copy of its sources (setuptools reuses an in-tree build/
    folder, which keeps modules since moved or deleted); by default with the setuptools already installed."""
    for old in out_dir.glob("ccfdm_suite-*.whl"):
        old.unlink()
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src"
        for pkg in PROJECT_PACKAGES:
            shutil.copytree(PROJECT_ROOT / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        for name in ("pyproject.toml", "README.md", "LICENSE"):
            shutil.copy2(PROJECT_ROOT / name, src / name)
        built = pip("wheel", "-q", "--no-deps", *([] if isolated else ["--no-build-isolation"]),
                    "-w", str(out_dir.resolve()), str(src))
    if built.returncode != 0:
        raise RuntimeError(f"this project's wheel: {(built.stderr.strip().splitlines() or ['?'])[-1]}")
    return next(out_dir.glob("ccfdm_suite-*.whl"))

"""sweeps.operations.device_bundle: every import is covered by the bundle and the image's packages; a trimmed wheel
keeps a RECORD that pip accepts; the real bundle (network or cached downloads) stays under 40 MiB and installs
offline into a fresh Python 3.12 whose only packages are the image's (torch aside: it cannot be had here),
where every project module that needs no torch imports and every kept suite task loads, steps and renders."""

import base64
import hashlib
import json
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

from sweeps.operations import device_bundle as bundle

ROOT = Path(__file__).resolve().parents[3]
# The interpreter of the offline-install test: CCFDM_TEST_PYTHON312, else pyenv's 3.12, else python3.12 on PATH.
PYTHON312 = Path(os.environ.get("CCFDM_TEST_PYTHON312")
                 or next(iter(sorted(Path.home().glob(".pyenv/versions/3.12*/bin/python3.12"))), None)
                 or shutil.which("python3.12") or "python3.12")


def test_every_import_is_covered_by_the_bundle_or_the_image():
    assert bundle.check_imports([]) == []
    imports = bundle.project_imports()
    assert {"torch", "dm_control", "hydra", "omegaconf", "mujoco"} <= set(imports)


def test_a_trimmed_wheel_drops_the_files_and_keeps_a_true_record(tmp_path):
    src = tmp_path / "pkg-1.0-py3-none-any.whl"
    with zipfile.ZipFile(src, "w") as z:
        z.writestr("pkg/__init__.py", "x = 1\n")
        z.writestr("pkg/big/asset.bin", b"\0" * 1000)
        z.writestr("pkg-1.0.dist-info/METADATA", "Metadata-Version: 2.1\nName: pkg\nVersion: 1.0\n")
        z.writestr("pkg-1.0.dist-info/RECORD", "stale\n")
    out, dropped = bundle.trim_wheel(src, tmp_path, ("pkg/big/",), label="suite")
    assert out.name == "pkg-1.0+suite-py3-none-any.whl" and dropped == {"pkg/big/": 1000}
    with zipfile.ZipFile(out) as z:
        names = set(z.namelist())
        assert "pkg/big/asset.bin" not in names and "pkg-1.0+suite.dist-info/METADATA" in names
        assert b"Version: 1.0+suite" in z.read("pkg-1.0+suite.dist-info/METADATA")
        for line in z.read("pkg-1.0+suite.dist-info/RECORD").decode().splitlines():
            name, digest, size = line.split(",")
            if name.endswith("RECORD"):
                continue
            data = z.read(name)
            expected = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
            assert digest == f"sha256={expected}" and int(size) == len(data)


def image_python(cache: Path) -> Path:
    """A Python 3.12 venv holding only the image's packages that exist for a CPU here (torch does not)."""
    venv = cache / "py312-image"
    python = venv / "bin" / "python"
    stamp = venv / ".image-packages"
    wanted = " ".join(p for p in bundle.IMAGE_PACKAGES if p != "torch")
    if stamp.exists() and stamp.read_text() == wanted:
        return python
    subprocess.run([str(PYTHON312), "-m", "venv", "--clear", str(venv)], check=True)
    got = subprocess.run([str(python), "-m", "pip", "install", "-q", "-c", str(ROOT / "constraints.txt"),
                          *wanted.split()], capture_output=True, text=True)
    if got.returncode != 0:
        pytest.skip(f"the image's packages for Python 3.12 could not be installed (no network?): {got.stderr[-300:]}")
    stamp.write_text(wanted)
    return python


@pytest.mark.system
@pytest.mark.skipif(not PYTHON312.exists(), reason=f"no Python 3.12 at {PYTHON312}")
def test_the_bundle_fits_and_installs_offline_under_python_312(tmp_path):
    try:
        out = bundle.build(tmp_path / "bundle")
    except RuntimeError as err:  # no network and nothing cached
        pytest.skip(f"the bundle could not be built here: {err}")
    assert bundle.bundle_size(out) <= bundle.MAX_BUNDLE_BYTES
    manifest = json.loads((out / "manifest.json").read_text())
    kept, left_out = manifest["tasks_kept"], manifest["tasks_left_out"]
    from ccfdm.harness.benchmark import PAPER_TASKS

    assert set(PAPER_TASKS) <= set(kept) and left_out == [t for t in left_out if t.startswith("dog_")] and left_out
    assert not any(w.startswith(("torch", "numpy")) for w in os.listdir(out / "wheels"))
    python = image_python(bundle.downloads_dir())
    home = tmp_path / "elsewhere"  # not the checkout: the installed project is what imports
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "MUJOCO_GL")}
    env.update(PYTHON=str(python), SITE=str(tmp_path / "site"), GL_ROOT=str(tmp_path / "gl-root"))
    script = f"source {out}/setup.sh && {python} -m sweeps.operations.device_bundle --verify {out}/manifest.json"
    proc = subprocess.run(["bash", "-c", script], cwd=home, env=env, capture_output=True, text=True, timeout=600)
    report = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert proc.returncode == 0, report["failed"]
    assert report["python"].startswith("3.12") and report["dm_control"].endswith("+suite")
    assert report["tasks_checked"] == len(kept) and "llvmpipe" in report["gl_renderer"]
    # The standard-library harness modules and the analysis import anywhere; the rest needs torch, which
    # the GPU image has.
    # (ccfdm.train too: it imports torch only inside main, once it has deferred the signals)
    assert {"ccfdm.harness.envs", "ccfdm.harness.benchmark", "ccfdm.harness.run_record",
            "ccfdm.harness.agent_registry", "analysis.table", "ccfdm.train"} <= set(report["imported"])
    assert {"ccfdm.harness.validation", "ccfdm.bench", "sweeps.grid"} <= set(report["needs_torch"])
    assert (tmp_path / "gl-root" / "usr" / "lib" / "x86_64-linux-gnu" / "libEGL.so.1").exists()
    shutil.rmtree(tmp_path / "site")

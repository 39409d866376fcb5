"""An agent added as the README's "Where to change what" says, in a copy of the project: one class in baselines/ and
one config in ccfdm/config/agent/. The registry finds it, and the fast tests that run over every agent of the
registry, or count its agents and the sweeps' methods, pass with it: adding it touches no test and no tool."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NAME = "sac_pixel_wide"  # a throwaway agent: SAC on pixels with a wider feature layer, settings alone
AGENT_CLASS = '''"""SAC-pixel with a 100-wide feature layer: a throwaway agent of the tests, settings alone."""

from dataclasses import dataclass

from ccfdm.harness.agent_schema import SACConfig
from ccfdm.harness.sac import SACAgent


@dataclass
class SACPixelWideConfig(SACConfig):
    pass


class SACPixelWideAgent(SACAgent):
    Config = SACPixelWideConfig
'''
AGENT_CONFIG = f"""# SAC on raw pixels with a 100-wide feature layer (a throwaway agent of the tests).
defaults:
  - _sac_core
  - _self_
_target_: baselines.{NAME}.SACPixelWideAgent
name: {NAME}
render_size: 84
crop_size: 84
augmentation: none
feature_dim: 100
"""
# The fast tests over the registry's agents (parametrized by agent_names()) and those that count agents or methods.
FAST_TIER = "not integration and not system"  # the markers of `make test`
REGISTRY_WIDE = ("tests/ccfdm/harness/test_agent_schema.py", "tests/ccfdm/harness/test_agent_registry.py",
                 "tests/sweeps/test_grid.py", "tests/sweeps/test_launch.py", "tests/sweeps/test_tune.py")
# Of those files, the tests that see the new agent: its own parameter, and those over the registry or its counts
# (the files' other tests do not read the registry, and run in the fast tier of the checkout itself).
OVER_THE_REGISTRY = f"{NAME} or count or paper_grid or present_agents or dry_run or probed or test_agent_registry"


def project_copy(dest: Path) -> Path:
    """The checkout's tracked files (and the shared vendored code the tests read), as a fresh clone holds them."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for name in filter(None, files.split("\0")):
        if (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)
    return dest


@pytest.mark.integration
def test_an_agent_added_as_the_readme_says_passes_the_registry_wide_fast_tests(tmp_path):
    copy = project_copy(tmp_path / "project")
    (copy / "baselines" / f"{NAME}.py").write_text(AGENT_CLASS)
    (copy / "ccfdm" / "config" / "agent" / f"{NAME}.yaml").write_text(AGENT_CONFIG)
    # The copy's packages come first on the path (python -m puts its working directory there), before the
    # editable install of this checkout.
    listed = subprocess.run([sys.executable, "-c", "import ccfdm, sys; from ccfdm.harness.agent_registry import "
                             "agent_names; print(ccfdm.__file__); print(' '.join(agent_names()))"],
                            cwd=copy, capture_output=True, text=True, timeout=120)
    where, names = listed.stdout.splitlines()
    assert where.startswith(str(copy)) and NAME in names.split(), listed.stderr
    tests = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", FAST_TIER,
                            "-n", "0", "-k", OVER_THE_REGISTRY, *REGISTRY_WIDE], cwd=copy, capture_output=True,
                           text=True, timeout=1500)
    assert tests.returncode == 0, tests.stdout[-4000:] + tests.stderr[-2000:]
    collected = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", FAST_TIER,
                                "--collect-only", "-k", OVER_THE_REGISTRY, *REGISTRY_WIDE], cwd=copy,
                               capture_output=True, text=True, timeout=300).stdout
    assert f"[{NAME}]" in collected, "the tests over every agent ran over it"

"""The README and the docs pages stay true: every `make` target, `python -m` module, project file and relative
link they name exists in the checkout."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
TOP = ("ccfdm/", "baselines/", "sweeps/", "analysis/", "results/", "tests/", "docs/", ".ci/")
TOP_FILES = ("Makefile", "pyproject.toml", "constraints.txt", "LICENSE", "README.md")
# Outputs the docs name that a clean checkout does not hold (git-ignored, made by the commands they document).
OUTPUTS = ("results/smoke", "results/optuna", "results/sweeps", "device-bundle", "wheelhouse")


def make_targets() -> set[str]:
    text = (ROOT / "Makefile").read_text()
    return set(re.findall(r"^([a-zA-Z][\w-]*)\s*:(?!=)", text, re.M))


def named(pattern: str):
    for page in PAGES:
        for m in re.finditer(pattern, page.read_text(), re.M):
            yield page.relative_to(ROOT), m.group(1)


def test_the_pages_exist_and_the_readme_is_short():
    assert (ROOT / "docs").is_dir() and len(PAGES) > 5
    assert len((ROOT / "README.md").read_bytes()) <= 12_500, "the README is the front door; the rest is in docs/"


def test_every_make_target_named_exists():
    targets = make_targets()
    missing = {(str(p), t) for p, t in named(r"(?:`|^)make ([a-z][a-z0-9-]*)") if t not in targets}
    assert not missing, f"make targets named but not in the Makefile: {sorted(missing)}"


def test_every_module_named_exists():
    missing = set()
    for page, module in named(r"python3? -m ([a-zA-Z_][\w.]*)"):
        if module.split(".")[0] in ("pip", "pytest", "venv"):
            continue
        path = ROOT / module.replace(".", "/")
        if not (path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()):
            missing.add((str(page), module))
    assert not missing, f"modules named but not in the checkout: {sorted(missing)}"


def project_paths():
    for page, text in named(r"`([^`\s]+)`"):
        path = text.split("::")[0].rstrip(".,;:")
        if any(c in path for c in "<>*{}$~|") or "..." in path or "=" in path:
            continue  # placeholders, globs, variables, overrides
        if path.startswith("results/runs/") or not (path.endswith("/") or "." in path.rsplit("/", 1)[-1]):
            continue  # example run directories; names without an extension (e.g. Rerun entity paths)
        if path.startswith(TOP) or path in TOP_FILES:
            yield page, path


def test_every_project_file_named_exists():
    missing = {(str(p), path) for p, path in project_paths()
               if not (ROOT / path).exists() and not path.startswith(OUTPUTS)}
    assert not missing, f"files named but not in the checkout: {sorted(missing)}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
        if re.match(r"[a-z]+://", target) or target.startswith("#"):
            continue
        if not (page.parent / target.split("#")[0]).exists():
            broken.append(target)
    assert not broken, f"{page.name}: links to nothing: {broken}"

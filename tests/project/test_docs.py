"""The README and the docs pages stay true: every `make` target, `python -m` module, project file or folder, test
(`file.py::test_name`), dotted name (`ccfdm.harness.losses.info_nce`), class attribute (`CCFDMAgent.update`) and
relative link they name exists in the checkout."""

import ast
import importlib
import importlib.util
import re
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
TOP = ("ccfdm/", "baselines/", "sweeps/", "analysis/", "results/", "tests/", "docs/", ".ci/")
TOP_FILES = ("Makefile", "pyproject.toml", "constraints.txt", "LICENSE", "README.md")
# A dotted name is a reference when it starts with a package of the project; `agent.batch_size=128` or
# `train.checkpoint_every_minutes` are config keys.
PACKAGES = ("ccfdm", "baselines", "sweeps", "analysis", "tests")
CLASS_PACKAGES = ("ccfdm", "baselines", "sweeps", "analysis")
# Classes of other projects quoted beside the suite's: CCFDM's official code (curl_sac_e2e_curiosity.py), presets.md.
OTHER_PROJECTS_CLASSES = ("CURL", "CurlSacAgentE2E_RI")
FENCE = re.compile(r"^[ \t]*```.*?^[ \t]*```", re.M | re.S)
DOTTED = re.compile(rf"(?:{'|'.join(PACKAGES)})(?:\.[A-Za-z_]\w*)+")
CLASS_ATTRIBUTE = re.compile(r"([A-Z]\w*)\.([A-Za-z_]\w*)")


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


# ---- the references in inline code ---------------------------------------------------------------------------------
def inline_words(text: str):
    """Each word of each inline code span, outside fenced blocks (shell sessions, configs): a span such as
    `ccfdm.view --serve` names `ccfdm.view`."""
    for span in re.findall(r"`([^`\n]+)`", FENCE.sub("", text)):
        for word in span.split():
            word = word.strip("\"'(),;").removesuffix("()")
            yield word if word.endswith("...") else word.rstrip(".,:")  # a sentence's stop; `name_...` a prefix


def references(text: str):
    """(kind, word) for each word of the text's inline code that names something of the project: a "path" (with an
    optional `::test`), a "dotted" name (module, module.function, module.Class.method) or a "class" attribute."""
    for word in inline_words(text):
        if "://" in word or "=" in word:
            continue  # URLs; Hydra overrides and make variables
        path = word.split("::")[0]
        if path.startswith(TOP) or path in TOP_FILES:
            if not any(c in path for c in "<>*{}$~|") and "..." not in path:  # placeholders, globs, variables
                yield "path", word
        elif DOTTED.fullmatch(word):
            yield "dotted", word
        elif CLASS_ATTRIBUTE.fullmatch(word):
            yield "class", word


def stale(texts: dict[str, str], kind: str) -> list[tuple[str, str, str]]:
    """(page, reference, why) for each reference of that kind in the texts that names nothing."""
    check = {"path": path_problem, "dotted": dotted_problem, "class": class_problem}[kind]
    found = []
    for page, text in texts.items():
        for k, word in references(text):
            if k == kind and (why := check(word)):
                found.append((page, word, why))
    return sorted(set(found))


@cache
def pages_texts() -> dict[str, str]:
    return {str(page.relative_to(ROOT)): page.read_text() for page in PAGES}


# ---- paths ---------------------------------------------------------------------------------------------------------
@cache
def committed_results() -> frozenset[str] | None:
    """The committed files under results/ (`git ls-files`); None outside a git checkout."""
    try:
        got = subprocess.run(["git", "ls-files", "-z", "results"], cwd=ROOT, capture_output=True, text=True)
    except OSError:  # no git
        return None
    return frozenset(got.stdout.split("\0")) - {""} if got.returncode == 0 else None


def git_ignored(path: str) -> bool:
    """An output of the commands the docs describe (results/smoke/, a study's journal.log): git ignores it, as a
    file or as a folder."""
    return any(subprocess.run(["git", "check-ignore", "-q", p], cwd=ROOT).returncode == 0 for p in (path, path + "/"))


@cache
def viewer_entity_paths() -> frozenset[str]:
    """The Rerun entity paths the viewer logs under (ccfdm/view.py's strings, e.g. `ccfdm/fdm_error`): names in the
    package's namespace that are no file."""
    tree = ast.parse((ROOT / "ccfdm" / "view.py").read_text())
    return frozenset(n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str))


def defined_names(tree: ast.AST) -> dict[str, ast.AST]:
    return {n.name: n for n in getattr(tree, "body", ())
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}


def node_problem(file: Path, node: str) -> str | None:
    """`file::test` or `file::Class::test`; a name ending in `...` stands for the names it starts."""
    scope: ast.AST = ast.parse(file.read_text())
    for name in re.sub(r"\[.*\]$", "", node).split("::"):
        names = defined_names(scope)
        if name.endswith("..."):
            matches = [n for n in names if n.startswith(name.removesuffix("..."))]
            if not matches:
                return f"no test starting {name.removesuffix('...')!r}"
            scope = names[matches[0]]
        elif name not in names:
            return f"no {name!r}"
        else:
            scope = names[name]
    return None


def path_problem(word: str) -> str | None:
    path, *node = word.split("::")
    if path.startswith("results/"):
        # results/ holds committed records beside what runs write there at run time (git-ignored)
        committed = committed_results()
        if committed is None:
            return None
        clean = path.rstrip("/")
        if clean == "results" or clean in committed or any(f.startswith(clean + "/") for f in committed):
            return None
        return None if git_ignored(clean) else "not a committed file or folder"
    if not (ROOT / path).exists():
        return None if path in viewer_entity_paths() else "no such file or folder"
    if node:
        return node_problem(ROOT / path, "::".join(node))
    return None


def test_every_project_file_named_exists():
    missing = stale(pages_texts(), "path")
    assert not missing, f"files (or tests) named but not in the checkout: {missing}"


# ---- dotted names --------------------------------------------------------------------------------------------------
@cache
def dotted_problem(name: str) -> str | None:
    """The longest importable module prefix of the name, imported, then each further part an attribute of it."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        module_name = ".".join(parts[:i])
        try:
            spec = importlib.util.find_spec(module_name)
        except ImportError:  # the parent is a module, not a package: the name's rest is attributes
            spec = None
        if spec is None:
            continue
        obj = importlib.import_module(module_name)
        for j, attr in enumerate(parts[i:], start=i):
            if not hasattr(obj, attr):
                return f"{'.'.join(parts[:j])} has no {attr!r}"
            obj = getattr(obj, attr)
        return None
    return "no such module"


def test_every_dotted_name_named_resolves():
    unresolved = stale(pages_texts(), "dotted")
    assert not unresolved, f"dotted names named that do not resolve: {unresolved}"


# ---- Class.attribute -----------------------------------------------------------------------------------------------
@cache
def project_classes() -> dict[str, list[tuple[frozenset[str], tuple[str, ...]]]]:
    """Each class defined in ccfdm/, baselines/, sweeps/ and analysis/: its name -> (its attributes: methods, class
    fields, `self.<name>` assignments; the names of its bases), one entry per definition. Read with `ast`, so that
    no heavy module is imported."""
    classes: dict[str, list[tuple[frozenset[str], tuple[str, ...]]]] = {}
    for package in CLASS_PACKAGES:
        for file in sorted((ROOT / package).rglob("*.py")):
            for cls in ast.walk(ast.parse(file.read_text())):
                if not isinstance(cls, ast.ClassDef):
                    continue
                attributes = set(defined_names(cls))
                for n in ast.walk(cls):
                    targets = n.targets if isinstance(n, ast.Assign) else [n.target] if isinstance(
                        n, (ast.AnnAssign, ast.AugAssign)) else []
                    for t in targets:
                        if isinstance(t, ast.Name) and n in cls.body:
                            attributes.add(t.id)
                        elif isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "self":
                            attributes.add(t.attr)
                bases = tuple(b.id if isinstance(b, ast.Name) else b.attr for b in cls.bases
                              if isinstance(b, (ast.Name, ast.Attribute)))
                classes.setdefault(cls.name, []).append((frozenset(attributes), bases))
    return classes


def has_attribute(cls: str, attribute: str, seen: frozenset[str] = frozenset()) -> bool:
    """The attribute on the class or, inherited, on a base class of the project."""
    return any(attribute in attributes or any(has_attribute(b, attribute, seen | {cls}) for b in bases if b not in seen)
               for attributes, bases in project_classes().get(cls, ()))


def class_problem(word: str) -> str | None:
    cls, attribute = CLASS_ATTRIBUTE.fullmatch(word).groups()
    if cls in OTHER_PROJECTS_CLASSES:
        return None
    if cls not in project_classes():
        return f"no class {cls} in {', '.join(CLASS_PACKAGES)} (another project's? then OTHER_PROJECTS_CLASSES)"
    return None if has_attribute(cls, attribute) else f"{cls} has no {attribute!r}"


def test_every_class_attribute_named_exists():
    missing = stale(pages_texts(), "class")
    assert not missing, f"Class.attribute named but not in the project: {missing}"


# ---- the checks themselves -----------------------------------------------------------------------------------------
def test_the_checks_flag_made_up_references_and_pass_what_is_no_reference():
    made_up = {"made_up.md": "`ccfdm.harness.losses.no_such_function`, `ccfdm.no_such_module`, `ccfdm/no_such_file.py`,"
                             " `results/no_such_table.md`, `tests/project/test_docs.py::test_no_such_...`,"
                             " `CCFDMAgent.no_such_method`, `NoSuchAgent.update`"}
    assert [w for _, w, _ in stale(made_up, "dotted")] == ["ccfdm.harness.losses.no_such_function",
                                                           "ccfdm.no_such_module"]
    assert [w for _, w, _ in stale(made_up, "path")] == ["ccfdm/no_such_file.py", "results/no_such_table.md",
                                                         "tests/project/test_docs.py::test_no_such_..."]
    assert [w for _, w, _ in stale(made_up, "class")] == ["CCFDMAgent.no_such_method", "NoSuchAgent.update"]

    real = {"real.md": "`ccfdm.harness.losses.info_nce`, `ccfdm.view --serve`, `ccfdm/harness/losses.py`,"
                       " `results/claims.md`, `tests/project/test_docs.py::test_the_checks_...`,"
                       " `CCFDMAgent.update`, `SACConfig.batch_size`"}
    assert {kind for kind, _ in references(real["real.md"])} == {"path", "dotted", "class"}
    no_references = {"prose.md": "`agent.batch_size=128`, `train.checkpoint_every_minutes`, `drqv2.py`, `curl_sac.py`,"
                                 " `results/runs/<task>/<method>/<budget>/seed<k>`, `results/smoke/`,"
                                 " `results/bench/*.json`, `https://github.com/facebookresearch/drqv2`,"
                                 " `ccfdm/fdm_error`, `make test`, `CURL.conpute_intrinsic_reward`\n"
                                 "```bash\npython -m ccfdm.train `ccfdm/no_such_file_in_a_fence.py`\n```\n"}
    for texts in (real, no_references):
        for kind in ("path", "dotted", "class"):
            assert not stale(texts, kind), (texts, kind)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
        if re.match(r"[a-z]+://", target) or target.startswith("#"):
            continue
        if not (page.parent / target.split("#")[0]).exists():
            broken.append(target)
    assert not broken, f"{page.name}: links to nothing: {broken}"

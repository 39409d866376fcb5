"""The import structure: no import circle (function-local imports included), and the rooms kept apart:
the harness imports no method, a method imports the harness but no other method, analysis reads files
only (no torch, no trainer)."""

import ast
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("ccfdm", "baselines", "sweeps", "analysis")
# The methods: CCFDM (its agent and its official-order reference update) and the baselines.
METHODS = {"ccfdm.agent": "ccfdm", "ccfdm.reference_update": "ccfdm"}
TOOLS = {"ccfdm.train", "ccfdm.view", "ccfdm.bench", "ccfdm.generalize", "ccfdm.board"}
# The command-line tools of the sweeps: they stand beside ccfdm's, on one floor above the harness.
SWEEP_TOOLS = {"sweeps.launch", "sweeps.tune", "sweeps.job", "sweeps.operations.campaign",
               "sweeps.operations.gpu_window",
               "sweeps.operations.import_records", "sweeps.operations.device_bundle", "sweeps.operations.wheelhouse",
               "sweeps.operations.soak"}


def project_modules() -> dict[str, Path]:
    mods = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            name = ".".join(f.relative_to(ROOT).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = f
    return mods


def import_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports anywhere in its body (top level or inside functions)."""
    mods = project_modules()
    graph = {}
    for name, path in mods.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                targets |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
        graph[name] = {t for t in targets if t in mods and t != name and t not in PACKAGES}
    return graph


def method_of(module: str) -> str | None:
    if module in METHODS:
        return METHODS[module]
    if module.startswith("baselines.") and module != "baselines.__init__":
        return module
    return None


def test_no_import_circle():
    graph = import_graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    cycles = []

    def visit(node, path):
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(path[path.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_harness_imports_no_method_and_a_method_no_other_method():
    graph = import_graph()
    for module, targets in graph.items():
        imported_methods = {method_of(t) for t in targets} - {None}
        if module.startswith("ccfdm.") and module not in METHODS and module not in TOOLS:
            assert not imported_methods, f"harness module {module} imports the method(s) {imported_methods}"
        if method_of(module):
            assert imported_methods <= {method_of(module)}, f"{module} imports another method: {imported_methods}"


# The harness modules with no dependency beyond the standard library: what analysis may share.
STDLIB_HARNESS = {"ccfdm.harness.benchmark", "ccfdm.harness.agent_registry", "ccfdm.harness.faults",
                  "ccfdm.harness.interrupts", "ccfdm.harness.provenance", "ccfdm.harness.run_record"}
# The harness modules that read the suite's config (OmegaConf and Hydra, no torch): the analysis composes a
# run's preset with them to tell which label its recorded config earns.
CONFIG_HARNESS = {"ccfdm.harness.ablations", "ccfdm.harness.hydra_config", "ccfdm.harness.method_labels"}
CONFIG_LIBRARIES = {"omegaconf", "hydra"}
# The harness module that reads a run's final Rerun recording back (rerun, no torch): what the results check shares.
RECORDING_HARNESS = {"ccfdm.harness.recordings"}


def import_time_nodes(tree: ast.AST):
    """The nodes a module runs as it is imported: all but function bodies (where a reader of records may import
    torch for the one call that needs it, as the checkpoint's read and write do)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        yield node
        yield from import_time_nodes(node)


def test_the_record_readers_import_without_torch():
    """What the analysis shares with the trainer imports where torch cannot be imported."""
    code = ("import sys; sys.modules['torch'] = None; "
            + "; ".join(f"import {m}" for m in sorted(STDLIB_HARNESS)) + "; import analysis.runs")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_analysis_reads_files_only():
    """Analysis imports no torch and no trainer: only itself, the standard-library harness modules (the
    protocol's facts, the agent registry, the run-record reader), which import nothing but the stdlib, the
    config modules (the ablation table, compose, presets), which add only OmegaConf and Hydra, and the reader of
    final recordings, which adds only rerun."""
    mods = project_modules()
    graph = import_graph()
    for module, targets in graph.items():
        if module.startswith("analysis"):
            foreign = ({t for t in targets if not t.startswith("analysis")} - STDLIB_HARNESS - CONFIG_HARNESS
                       - RECORDING_HARNESS)
            assert not foreign, f"{module} imports {foreign}"
            assert "import torch" not in mods[module].read_text(), f"{module} imports torch"
    for group, libraries in ((STDLIB_HARNESS, set()), (CONFIG_HARNESS, CONFIG_LIBRARIES),
                             (RECORDING_HARNESS, {"rerun"})):
        for module in group:
            for node in import_time_nodes(ast.parse(mods[module].read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in mods else node.module
                          for a in node.names] if isinstance(node, ast.ImportFrom) and node.module else [])
                for name in names:
                    top = name.split(".")[0]
                    assert top in sys.stdlib_module_names | {"__future__"} | libraries or \
                        name in STDLIB_HARNESS | (CONFIG_HARNESS if libraries else set()), \
                        f"{module} imports {name}: it must stay " \
                        f"{'config-only' if libraries else 'standard-library only'}"


def test_no_tool_imports_another_tool():
    """The tools stand side by side: each uses the harness, the methods and the sweeps' libraries (grid, compose,
    selection, locks, existing_runs, landing), never another tool (a hook the loop locates by name, as it locates
    agents, is no import)."""
    graph = import_graph()
    tools = TOOLS | SWEEP_TOOLS
    for module in tools:
        other = {t for t in graph.get(module, ()) if t in tools and t != module}
        assert not other, f"{module} imports the tool(s) {sorted(other)}"


def test_the_harness_names_each_of_its_rooms():
    """Every module and sub-package of ccfdm/harness has its line in the package's room map (its docstring), and the
    map names none that is gone."""
    import ccfdm.harness

    harness = ROOT / "ccfdm" / "harness"
    modules = {p.stem for p in harness.glob("*.py") if p.stem != "__init__"}
    modules |= {p.parent.name for p in harness.glob("*/__init__.py")}
    listed = set(re.findall(r"^ {4}(\w+(?:, \w+)*) {2,}", ccfdm.harness.__doc__, re.M))
    listed = {name for entry in listed for name in entry.split(", ")}
    assert modules - listed == set(), f"harness modules missing from ccfdm/harness/__init__.py: {modules - listed}"
    assert listed - modules == set(), f"ccfdm/harness/__init__.py names modules that do not exist: {listed - modules}"

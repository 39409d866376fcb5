"""Sweep specs (the yaml files in sweeps/), their cells (one ccfdm.train run each), and the plan
(which cells are done, which resume, which are new).

    spec = load_spec("paper_grid", tasks=["cartpole_swingup"])
    cells = expand(spec)            # every cell composed and validated, nothing trained
    plan = make_plan(cells, spec)   # status of each cell's run dir
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ccfdm.harness import validation
from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.method_labels import split_label
from ccfdm.harness.provenance import config_fingerprint
from ccfdm.harness.run_record import run_dir_for
from sweeps.compose import SWEEPS_DIR, compose_run
from sweeps.existing_runs import ExistingRun, read_run, scan_runs
from sweeps.locks import is_locked
from sweeps.selection import split_method


def spec_names() -> list[str]:
    """Every spec in sweeps/ (files starting with `_` are shared parts): the sweeps and the tools' queues."""
    return sorted(p.stem for p in SWEEPS_DIR.glob("*.yaml") if not p.stem.startswith("_"))


def queue_tool(name: str) -> str | None:
    """The tool whose queue spec `name` is (its top-level `queue.tool`), or None for a sweep."""
    spec = yaml.safe_load((SWEEPS_DIR / f"{name}.yaml").read_text()) or {}
    return (spec.get("queue") or {}).get("tool")


def sweep_names() -> list[str]:
    """The specs `make sweep` offers: those that are no tool's queue (cpu_campaign, gpu_window)."""
    return [n for n in spec_names() if queue_tool(n) is None]


def load_sweep_config(name: str, hydra_overrides: list[str] | None = None) -> DictConfig:
    """The sweep's Hydra config (as `python -m sweeps.job --config-name <name>` composes it), with
    the hydra node, so launcher overrides are checked too."""
    if name not in spec_names():
        raise ValueError(f"sweep: unknown sweep {name!r}; valid sweeps: {', '.join(sweep_names())}")
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(SWEEPS_DIR), version_base="1.3"):
            cfg = compose(config_name=name, overrides=list(hydra_overrides or []), return_hydra_config=True)
    except (HydraException, OmegaConfBaseException) as err:
        raise ValueError(f"sweep overrides {' '.join(hydra_overrides or [])}: {str(err).splitlines()[0]}") from None
    return cfg


def load_spec(name: str, hydra_overrides: list[str] | None = None, *, tasks=None, methods=None, seeds=None,
              budget=None, extra_overrides=None, runs_root=None) -> DictConfig:
    """The sweep config with the command line's selections applied (they replace the yaml's lists)."""
    cfg = load_sweep_config(name, hydra_overrides)
    sweep = cfg.sweep
    if tasks is not None:
        sweep.tasks = list(tasks)
    if methods is not None:
        sweep.methods = list(methods)
    if seeds is not None:
        sweep.seeds = list(seeds)
    if budget is not None:
        sweep.budget = int(budget)
    if extra_overrides:
        sweep.overrides = list(sweep.overrides) + list(extra_overrides)
    if runs_root is not None:
        sweep.runs_root = str(runs_root)
    return cfg


@dataclass(frozen=True)
class Cell:
    task: str
    method: str            # meta.json's method: agent or agent+ablation
    agent: str
    ablation: str | None
    seed: int
    budget: int
    run_dir: str
    overrides: tuple[str, ...]  # the full ccfdm.train command line (run_dir included)
    note: str = ""         # e.g. "similarity_bilinear is ccfdm's default: shared with ccfdm"
    config_fingerprint: str = ""  # meta.json's fingerprint of the run this cell trains, from expand's one compose
    action_repeat: int = 0  # the run's action repeat (its config's: the task's, or an agent's own protocol's)

    @property
    def key(self) -> tuple:
        return (self.task, self.method, self.seed, self.budget)

    def command(self) -> str:
        return "python -m ccfdm.train " + " ".join(self.overrides)

    def fingerprint(self) -> str:
        """The config fingerprint (meta.json's) of the run this cell's command trains (seed and run dir are no part of
        it, so one compose per task and method serves every seed)."""
        if self.config_fingerprint:
            return self.config_fingerprint
        return config_fingerprint(self.settings())

    def settings(self) -> dict:
        """The resolved config of the run this cell's command trains."""
        return OmegaConf.to_container(compose_run(list(self.overrides)), resolve=True)




def single_cells(spec: DictConfig, entries, field: str) -> list[Cell]:
    """Runs beside the grid, one per "<task>/<method>/<seed>" entry (a campaign's `queue.extra`: a method that the
    grid of sweep.methods does not hold): each is the one cell of the spec with that task, method and seed (its
    budget, overrides and runs root), composed and validated as `expand` does. ValueError naming `field`."""
    cells = []
    for entry in entries:
        parts = str(entry).split("/")
        if len(parts) != 3 or not all(parts) or not parts[2].isdigit():
            raise ValueError(f"{field}: {str(entry)!r} is not <task>/<method>/<seed>")
        task, method, seed = parts
        one = OmegaConf.merge(spec, {"sweep": {"tasks": [task], "methods": [method], "seeds": [int(seed)]}})
        try:
            cells += expand(one)
        except ValueError as err:
            raise ValueError(f"{field}: {str(entry)!r}: {err}") from None
    return cells


def _agent_section(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg.agent, resolve=True)


def sweep_settings(s: DictConfig) -> tuple[int, list[int], list[str]]:
    """The sweep's budget, seeds and extra overrides, checked (ValueError naming the field)."""
    for fld in ("tasks", "methods", "seeds"):
        if not s[fld]:
            raise ValueError(f"sweep.{fld}: empty")
    budget = int(s.budget)
    if budget <= 0:
        raise ValueError(f"sweep.budget: must be > 0, got {budget}")
    seeds = [int(x) for x in s.seeds]
    if any(x < 0 for x in seeds):
        raise ValueError(f"sweep.seeds: must be >= 0, got {list(seeds)}")
    extra = [str(o) for o in s.overrides]
    for o in extra:
        key = o.lstrip("+~").split("=", 1)[0]
        if key in ("agent", "task", "seed", "env_steps", "run_dir", "ablation"):
            raise ValueError(f"sweep.overrides: {o!r} sets {key}, which the sweep sets per run "
                             f"(use --tasks/--methods/--seeds/--budget)")
    return budget, seeds, extra


def method_parts(method: str, agents: list[str], ablations) -> tuple[str, str | None, list[str]]:
    """A method's agent, its ablation label and the agent overrides that label stands for (labels compose:
    batch_size_128+schedule_merged); ValueError naming an unknown agent or ablation."""
    agent, ablation = split_method(method)
    if agent not in agents:
        raise ValueError(f"sweep.methods: {method!r}: unknown agent {agent!r}; valid agents: {', '.join(agents)}")
    parts = split_label(ablation)
    for part in parts:
        if part not in ablations:
            raise ValueError(f"sweep.methods: {method!r}: unknown ablation {part!r}; "
                             f"valid ablations: {', '.join(sorted(ablations))}")
    return agent, ablation, [str(o) for part in parts for o in ablations[part]]


def compose_once(composed: dict, overrides: list[str]) -> DictConfig:
    """compose_run, once per list of overrides in `composed` (an agent's plain config serves each of its
    ablations)."""
    key = tuple(overrides)
    if key not in composed:
        composed[key] = compose_run(list(overrides))
    return composed[key]


def labelled_overrides(method: str, agent: str, ablation: str | None, abl_overrides: list[str], base: list[str],
                       seed: int, composed: dict) -> tuple[str, str, list[str]]:
    """The label, note and overrides of a method's runs on one task: an ablation that leaves the agent's config as
    it is is the agent's default, so its runs are the agent's own (labelled so, with a note saying why)."""
    if not ablation:
        return method, "", base
    plain_cfg = compose_once(composed, base + [f"seed={seed}", "run_dir=_"])
    abl_cfg = compose_once(composed, base + abl_overrides + [f"seed={seed}", "run_dir=_"])
    if _agent_section(plain_cfg) == _agent_section(abl_cfg):
        return agent, f"{ablation} is {agent}'s default: shared with the {agent} runs", base
    return method, "", base + abl_overrides + [f"ablation={ablation}"]


def checked_fingerprint(cfg: DictConfig, task: str, method: str, validate: bool) -> str:
    """The config fingerprint of a task's and method's runs, their config validated first when `validate`."""
    if validate:
        try:
            validation.validate(cfg)
        except ValueError as err:
            raise ValueError(f"sweep: {task} / {method}: {err}") from None
    return config_fingerprint(OmegaConf.to_container(cfg, resolve=True))


def expand(spec: DictConfig, validate: bool = True) -> list[Cell]:
    """Every (task, method, seed) of the sweep as a Cell; each (task, method) config is composed
    through Hydra and validated (ccfdm.harness.validation.validate) -- bad input fails here, before any run."""
    s = spec.sweep
    ablations = spec.get("ablations") or {}
    budget, seeds, extra = sweep_settings(s)
    agents = agent_names()
    cells: list[Cell] = []
    seen: dict[tuple, Cell] = {}
    composed: dict[tuple, DictConfig] = {}
    for method in dict.fromkeys(str(m) for m in s.methods):
        agent, ablation, abl_overrides = method_parts(method, agents, ablations)
        for task in dict.fromkeys(str(t) for t in s.tasks):
            base = [f"agent={agent}", f"task={task}", f"env_steps={budget}", *extra]
            label, note, ablated = labelled_overrides(method, agent, ablation, abl_overrides, base, seeds[0],
                                                      composed)
            cfg = compose_once(composed, ablated + [f"seed={seeds[0]}", "run_dir=_"])  # the one compose of these cells
            fingerprint = checked_fingerprint(cfg, task, method, validate)
            for seed in seeds:
                run_dir = run_dir_for(str(s.runs_root), task, label, budget, seed)
                cell = Cell(task, label, agent, ablation if label != agent else None, seed, budget, run_dir,
                            tuple(ablated + [f"seed={seed}", f"run_dir={run_dir}"]), note, fingerprint,
                            int(cfg.action_repeat))
                if cell.key in seen:  # e.g. ccfdm and ccfdm+similarity_bilinear: one run
                    continue
                seen[cell.key] = cell
                cells.append(cell)
    return cells


# ---- plan ---------------------------------------------------------------------------------------
@dataclass
class CellState:
    cell: Cell
    state: str           # done | covered | resume | running | failed | new
    detail: str = ""
    done_env_steps: int = 0


@dataclass
class Plan:
    states: list[CellState]
    runs_root: Path
    existing: list[ExistingRun] = field(default_factory=list)

    def by_state(self, *names) -> list[CellState]:
        return [c for c in self.states if c.state in names]

    @property
    def pending(self) -> list[CellState]:
        return self.by_state("resume", "new")


def make_plan(cells: list[Cell], runs_root: str | Path, retry_failed: bool = False) -> Plan:
    """Classify each cell from the files on disk (nothing is changed):

    done     its run dir holds a finished run
    covered  another finished run with this task/method/seed has an eval at this budget
             (e.g. a 500k run covers the 100k cell: `make table` reads it from there)
    running  its run dir is locked by a live process (another launch); left alone
    resume   its run dir holds an interrupted run (or a killed one): resumes from its checkpoint
    failed   its run dir holds a failed run (non-finite loss); rerun only with --retry-failed
    new      nothing there yet
    """
    existing = scan_runs(Path(runs_root))
    finished_at: dict[tuple, ExistingRun] = {}
    for run in existing:
        m = run.meta
        if run.status != "finished":
            continue
        for step in run.eval_steps:
            finished_at.setdefault((m.get("task"), m.get("method"), m.get("seed"), step), run)
    states = []
    for cell in cells:
        run = read_run(Path(cell.run_dir))
        if run is not None and run.status == "finished":
            states.append(CellState(cell, "done", str(cell.run_dir), cell.budget))
            continue
        other = finished_at.get((cell.task, cell.method, cell.seed, cell.budget))
        if other is not None and run is None:
            states.append(CellState(cell, "covered", f"by {other.path} ({other.meta.get('env_steps')} env steps)",
                                    cell.budget))
            continue
        if is_locked(cell.run_dir):
            states.append(CellState(cell, "running", "locked by a live process"))
            continue
        if run is None:
            states.append(CellState(cell, "new"))
            continue
        last = max(run.eval_steps) if run.eval_steps else 0
        if run.status == "failed" and not retry_failed:
            failure = run.meta.get("failure") or {}
            states.append(CellState(cell, "failed", f"{failure.get('loss') or failure.get('error') or ''} "
                                                    f"at env step {failure.get('env_step')}".strip(), last))
            continue
        states.append(CellState(cell, "resume", f"{run.status} at ~{last} env steps", last))
    return Plan(states, Path(runs_root), existing)

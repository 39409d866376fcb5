"""Load our run directories into tidy DataFrames, validating them on the way.

A run is a directory holding `meta.json` and `eval.csv` (written by the training harness).
Anything that cannot be trusted is never averaged in: it goes to `RunSet.skipped` with its
path and the reason, and the table prints that list.

    runset = load_runs([Path("results/runs")])
    scores, notes = scores_at_budget(runset, 100_000)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from omegaconf import OmegaConf

from ccfdm.harness.benchmark import EPISODE_ENV_STEPS
from ccfdm.harness.method_labels import config_label
from ccfdm.harness.provenance import run_threads, training_commits, training_platforms
from ccfdm.harness.run_record import (
    CONFIG_NAME,
    EVAL_FIELDS,
    EVAL_NAME,
    META_NAME,
    EvalFormatError,
    check_finished_digests,
    check_meta,
    find_runs,
    read_eval,
    read_meta,
)

# Columns of `RunSet.runs` (one row per loaded run).
RUN_COLUMNS = [
    "path", "task", "method", "seed", "budget", "status", "config_fingerprint",
    "start_time", "end_time", "n_evals", "last_env_step", "commits", "threads", "platforms",
    "recorded_method", "replay_capacity", "replay_slots_needed",
]
# Columns of `RunSet.evals` (one row per run and evaluation).
EVAL_TIDY_COLUMNS = ["path", "task", "method", "seed", "budget", "status", "env_step", "score"]
# Columns of the per-run scores used by the table, the intervals and Fig. 3.
SCORE_COLUMNS = ["source", "method", "task", "seed", "env_steps", "read_at_env_step", "score", "origin"]


@dataclass
class Skipped:
    path: str
    reason: str


@dataclass
class RunSet:
    runs: pd.DataFrame  # RUN_COLUMNS, only runs whose files parsed
    evals: pd.DataFrame  # EVAL_TIDY_COLUMNS
    skipped: list[Skipped] = field(default_factory=list)  # bad input, never averaged in


def display_path(path: Path) -> str:
    """Path relative to the current directory when possible: shorter footnotes, still exact."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def describe_seeds(seeds) -> str:
    """Seeds as the notes print them: 'seed 1', 'seeds 1, 2'."""
    return f"seed{'s' if len(seeds) > 1 else ''} {', '.join(str(x) for x in sorted(seeds))}"


# Why the notes list runs that trained at other thread counts or on other CPU platforms.
MIXED_COMPUTE_WHY = ("CPU floating point follows the thread count and the platform (vendor and vector ISA; "
                     "meta.json `threads`, `cpu_platform`)")


def describe_threads(threads: float) -> str:
    """A run's `threads` as the notes print it: 'at 1 thread', 'at 2 threads'."""
    return f"at {int(threads)} thread{'s' if threads > 1 else ''}"


def describe_platforms(platforms: str) -> str:
    """A run's `platforms` as the notes print it: 'on A, then B', or 'not recorded' (runs from before the field)."""
    return f"on {platforms.replace(';', ', then ')}" if platforms else "not recorded"


class RunRefused(Exception):
    """A run whose records cannot be trusted; the message is the reason it is skipped."""


def run_config(run_dir: Path) -> dict | None:
    """The run's config.yaml as a dict, None where it has none; RunRefused where it is unreadable."""
    path = Path(run_dir) / CONFIG_NAME
    try:
        config = OmegaConf.to_container(OmegaConf.load(path)) if path.is_file() else None
    except Exception as err:
        raise RunRefused(f"config.yaml unreadable: {str(err).splitlines()[0]}") from None
    return config if isinstance(config, dict) else None


def run_label(run_dir: Path, meta: dict) -> tuple[str | None, str | None]:
    """The label a run is grouped by: the one its config.yaml earns today (ccfdm.harness.method_labels.config_label),
    so a run trained under a preset's earlier default is relabelled or refused, never averaged with the new
    preset's runs. (label, None), or (None, the reason it is refused)."""
    try:
        return config_label(meta, run_config(run_dir))
    except RunRefused as refused:
        return None, str(refused)


def replay_slots_needed(config: dict | None) -> int | None:
    """The replay slots that keep every frame a run writes, from its config: one per agent step and one per
    episode's first frame (ccfdm.harness.replay); None where the config lacks env_steps or action_repeat."""
    env_steps, action_repeat = (config or {}).get("env_steps"), (config or {}).get("action_repeat")
    if not isinstance(env_steps, int) or not isinstance(action_repeat, int) or action_repeat < 1:
        return None
    return -(-env_steps // action_repeat) + -(-env_steps // EPISODE_ENV_STEPS)


def replay_capacity(config: dict | None) -> int | None:
    """The run's train.replay_capacity (slots), None where its config does not record one."""
    capacity = ((config or {}).get("train") or {}).get("replay_capacity")
    return capacity if isinstance(capacity, int) else None


def read_eval_csv(path: Path) -> pd.DataFrame:
    """One eval.csv, validated by the suite's one reader (EvalFormatError naming the problem), as a DataFrame."""
    rows = read_eval(path)
    df = pd.DataFrame(rows, columns=EVAL_FIELDS)
    df["env_step"] = df["env_step"].astype(np.int64)
    return df


def evals_without_meta(root: Path) -> list[Skipped]:
    """Every eval.csv below `root` with no meta.json beside it (a run the harness did not record)."""
    return [Skipped(display_path(eval_path.parent), "eval.csv without meta.json")
            for eval_path in sorted(root.rglob(EVAL_NAME)) if not (eval_path.parent / META_NAME).is_file()]


def checked_meta(run_dir: Path) -> dict:
    """The run's meta.json, checked, and a finished run's records checked against its digests (RunRefused)."""
    try:
        meta = check_meta(read_meta(run_dir / META_NAME))
    except ValueError as err:
        raise RunRefused(str(err)) from None
    try:
        check_finished_digests(run_dir, meta)
    except ValueError as err:
        raise RunRefused(str(err)) from None
    return meta


def run_evaluations(run_dir: Path, meta: dict) -> pd.DataFrame:
    """The run's eval.csv; an empty one for a run that has not finished and has none yet (RunRefused)."""
    eval_path = run_dir / EVAL_NAME
    if eval_path.is_file():
        try:
            return read_eval_csv(eval_path)
        except EvalFormatError as err:
            raise RunRefused(str(err)) from None
    if meta["status"] == "finished":
        raise RunRefused("status finished but no eval.csv")
    return pd.DataFrame({"env_step": pd.Series(dtype=np.int64), "mean_return": pd.Series(dtype=float)})


def run_row(where: str, meta: dict, method: str, ev: pd.DataFrame, config: dict | None) -> dict:
    """The run's row of `RunSet.runs` (RUN_COLUMNS)."""
    return {
        "path": where,
        "task": meta["task"],
        "method": method,
        "seed": meta["seed"],
        "budget": meta["env_steps"],
        "status": meta["status"],
        "config_fingerprint": str(meta.get("config_fingerprint") or "<missing>"),
        "start_time": str(meta.get("start_time") or ""),
        "end_time": str(meta.get("end_time") or ""),
        "n_evals": len(ev),
        "last_env_step": int(ev["env_step"].iloc[-1]) if len(ev) else None,
        "commits": training_commits(meta),
        "threads": run_threads(meta),
        "platforms": training_platforms(meta),
        "recorded_method": meta["method"],
        "replay_capacity": replay_capacity(config),
        "replay_slots_needed": replay_slots_needed(config),
    }


def load_run(run_dir: Path, where: str) -> tuple[dict, list[tuple]]:
    """One run's row of `RunSet.runs` and its rows of `RunSet.evals` (EVAL_TIDY_COLUMNS); RunRefused when
    its meta.json, its digests, its label or its eval.csv cannot be trusted."""
    meta = checked_meta(run_dir)
    config = run_config(run_dir)
    method, refused = config_label(meta, config)
    if refused:
        raise RunRefused(refused)
    ev = run_evaluations(run_dir, meta)
    evals = [(where, meta["task"], method, meta["seed"], meta["env_steps"], meta["status"], int(step), float(score))
             for step, score in zip(ev["env_step"], ev["mean_return"])]
    return run_row(where, meta, method, ev, config), evals


def drop_mixed_configs(runs_df: pd.DataFrame, evals_df: pd.DataFrame
                       ) -> tuple[pd.DataFrame, pd.DataFrame, list[Skipped]]:
    """Every finished run of a task/method/budget group whose runs have different config fingerprints is dropped
    (the whole group: no majority vote) and reported."""
    finished = runs_df[runs_df["status"] == "finished"]
    skipped, bad_paths = [], set()
    for (task, method, budget), group in finished.groupby(["task", "method", "budget"]):
        if group["config_fingerprint"].nunique() > 1:
            prints = ", ".join(sorted({fp[:10] for fp in group["config_fingerprint"]}))
            for path in group["path"]:
                skipped.append(Skipped(path, f"mixed config_fingerprint in group {task}/{method}/"
                                             f"{budget} ({prints}); whole group skipped"))
                bad_paths.add(path)
    return (runs_df[~runs_df["path"].isin(bad_paths)].reset_index(drop=True),
            evals_df[~evals_df["path"].isin(bad_paths)].reset_index(drop=True), skipped)


def load_runs(roots: list[Path]) -> RunSet:
    """Every run below `roots` (found by meta.json, recursively), validated.

    Skipped (reported, never averaged in): unreadable meta.json, malformed eval.csv, an eval.csv
    with no meta.json beside it, a finished run with no eval.csv, a run whose config matches no preset
    today (`run_label`), and every finished run of a task/method/budget group whose runs have different
    config fingerprints (mixed configs). A run's `method` is the label its config earns (`run_label`);
    `recorded_method` is meta.json's.
    """
    runs, evals, skipped = [], [], []
    for root in map(Path, roots):
        if not root.is_dir():
            continue
        skipped += evals_without_meta(root)
        for run_dir in find_runs(root):
            where = display_path(run_dir)
            try:
                row, run_evals = load_run(run_dir, where)
            except RunRefused as refused:
                skipped.append(Skipped(where, str(refused)))
                continue
            runs.append(row)
            evals += run_evals
    runs_df, evals_df, mixed = drop_mixed_configs(pd.DataFrame(runs, columns=RUN_COLUMNS),
                                                  pd.DataFrame(evals, columns=EVAL_TIDY_COLUMNS))
    return RunSet(runs=runs_df, evals=evals_df, skipped=skipped + mixed)


def scores_at_budget(runset: RunSet, budget: int) -> tuple[pd.DataFrame, list[str]]:
    """Per-run scores at exactly `budget` env steps, and notes on runs that were not used.

    A run contributes iff its status is "finished" and eval.csv has env_step == budget. A run
    trained for a longer budget contributes its eval at `budget` (read from the same run, as
    the paper does). One run per (task, method, seed): a run whose own budget equals `budget`
    is preferred, then the shortest budget, then the latest end_time; the others are noted.
    """
    runs, evals = runset.runs, runset.evals
    notes = []
    for row in runs[runs["status"] != "finished"].itertuples():
        last = "none" if row.last_env_step is None or pd.isna(row.last_env_step) else int(row.last_env_step)
        if row.budget >= budget:
            notes.append(f"not averaged in: {row.path} ({row.status}, last env_step {last})")

    at = evals[(evals["status"] == "finished") & (evals["env_step"] == budget)]
    finished = runs[(runs["status"] == "finished") & (runs["budget"] >= budget)]
    for row in finished[~finished["path"].isin(at["path"])].itertuples():
        last = "none" if pd.isna(row.last_env_step) else int(row.last_env_step)
        notes.append(f"not averaged in: {row.path} (finished, but no eval at exactly env_step "
                     f"{budget}; last env_step {last})")

    at = at.merge(runs[["path", "end_time"]], on="path")
    at = at.assign(own=(at["budget"] != budget).astype(int))
    at = at.sort_values(["own", "budget", "end_time"], ascending=[True, True, False])
    keep = at.drop_duplicates(["task", "method", "seed"], keep="first")
    for row in at[~at.index.isin(keep.index)].itertuples():
        used = keep[(keep["task"] == row.task) & (keep["method"] == row.method) & (keep["seed"] == row.seed)]
        notes.append(f"not averaged in at {budget}: {row.path} (same seed as {used['path'].iloc[0]}, "
                     f"which is used)")

    scores = pd.DataFrame({
        "source": "ours",
        "method": keep["method"],
        "task": keep["task"],
        "seed": keep["seed"],
        "env_steps": budget,
        "read_at_env_step": keep["env_step"],
        "score": keep["score"],
        "origin": keep["path"],
    }, columns=SCORE_COLUMNS)
    return scores.sort_values(["task", "method", "seed"]).reset_index(drop=True), notes


def curve_points(runset: RunSet) -> pd.DataFrame:
    """Evaluation curves of finished runs: one run per (task, method, seed), the longest one.

    Columns: source, method, task, seed, env_step, score, origin (the run's path, as in SCORE_COLUMNS).
    """
    runs = runset.runs[runset.runs["status"] == "finished"]
    runs = runs.sort_values(["budget", "end_time"], ascending=[False, False])
    keep = runs.drop_duplicates(["task", "method", "seed"], keep="first")["path"]
    ev = runset.evals[runset.evals["path"].isin(keep)]
    out = ev[["method", "task", "seed", "env_step", "score", "path"]].rename(columns={"path": "origin"})
    out.insert(0, "source", "ours")
    return out.reset_index(drop=True)

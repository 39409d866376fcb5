"""What the table and the figures read: our runs, the published curves and the paper's Table 1, collected once.

    data = collect(args)   # args: the input options of analysis.table / analysis.curves (analysis.add_input_options)
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from analysis import BUDGETS, DEFAULT_METHODS, OWN_PROTOCOL_AGENTS, PAPER_METHODS, reference_dir
from analysis.external import (
    default_files,
    external_scores_at_budget,
    load_external,
    ours_label,
    ours_protocol,
    protocol_of,
    published_label,
    smaller_replay,
)
from analysis.runs import RunSet, load_runs, scores_at_budget

OWN_PROTOCOL_COLUMNS = ["path", "label", "protocol"]


@dataclass
class Column:
    label: str  # header shown in the table
    kind: str  # "ours", "external", "paper"
    method: str  # method label in the source data
    protocol: str = ""  # an external column's protocol, in words (none of them is this suite's)


def is_own_protocol(method: str) -> bool:
    """A label of an agent on a protocol of its own (drqv2: DrQ-v2's), not this suite's."""
    return method.partition("+")[0] in OWN_PROTOCOL_AGENTS


def own_protocol_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """Each of our runs of an agent on a protocol of its own, with the label it sits under beside the published
    curves of that protocol and that protocol in words (analysis.external.ours_label, ours_protocol): a run whose
    replay kept fewer frames than the protocol's (train.replay_capacity below what the run writes, read from its
    config.yaml) is labelled so. OWN_PROTOCOL_COLUMNS."""
    rows = []
    for run in runs[runs["method"].astype(str).map(is_own_protocol)].itertuples():
        capacity, needed = (None if pd.isna(v) else int(v) for v in (run.replay_capacity, run.replay_slots_needed))
        smaller = smaller_replay(run.method, capacity, needed)
        rows.append([run.path, ours_label(run.method, smaller), ours_protocol(run.method, smaller)])
    return pd.DataFrame(rows, columns=OWN_PROTOCOL_COLUMNS)


def load_paper(path: Path) -> pd.DataFrame:
    """The paper's Table 1: env_steps, task, method, mean, std (absent rows = '-' in the paper)."""
    df = pd.read_csv(path)
    missing = [c for c in ("env_steps", "task", "method", "mean", "std") if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
    return df


def paper_cell(paper: pd.DataFrame, method: str | None, task: str, budget: int) -> tuple[float, float]:
    """The paper's (mean, std) of one Table 1 cell; (nan, nan) where the paper has none."""
    hit = paper[(paper["method"] == method) & (paper["task"] == task) & (paper["env_steps"] == budget)]
    return (float(hit["mean"].iloc[0]), float(hit["std"].iloc[0])) if len(hit) else (float("nan"), float("nan"))


def external_files(args: argparse.Namespace) -> list[Path]:
    files = [] if args.no_external else default_files(reference_dir())
    seen = {f.resolve() for f in files}
    files += [f for f in args.external if f.resolve() not in seen]
    return files


def collect(args) -> dict:
    """Everything the table and the figures need, from the run roots and the reference files."""
    runset: RunSet = load_runs(args.runs)
    ext_files = external_files(args)
    curves = load_external(ext_files)
    ours, ext, notes = [], [], []
    for budget in BUDGETS:
        scores, budget_notes = scores_at_budget(runset, budget)
        ours.append(scores)
        notes += [n for n in budget_notes if n not in notes]
        ext.append(external_scores_at_budget(curves, budget))
    ours = pd.concat(ours, ignore_index=True)
    ext = pd.concat(ext, ignore_index=True)

    # --methods fixes the columns (and only their runs are read); by default the suite's methods, then any
    # other label found.
    if args.methods:
        known = list(DEFAULT_METHODS) + sorted(set(ours["method"]) - set(DEFAULT_METHODS))
        unknown = [m for m in args.methods if m not in known]
        if unknown:
            raise ValueError(f"--methods: unknown method label(s) {', '.join(unknown)}; known: {', '.join(known)}")
        ours = ours[ours["method"].isin(args.methods)].reset_index(drop=True)
    # Our runs of an agent on a protocol of its own (drqv2: DrQ-v2's) join the published curves, as another
    # protocol: no column of this suite's protocol holds them.
    own_runs = own_protocol_runs(runset.runs)
    own_label_of_run = dict(zip(own_runs["path"], own_runs["label"]))
    own = ours["method"].astype(str).map(is_own_protocol).astype(bool)
    ext = pd.concat([ext, ours[own].assign(method=ours.loc[own, "origin"].map(own_label_of_run))], ignore_index=True)
    ours = ours[~own].reset_index(drop=True)
    our_labels = [m for m in args.methods if not is_own_protocol(m)] if args.methods else \
        list(DEFAULT_METHODS) + sorted(set(ours["method"]) - set(DEFAULT_METHODS))
    columns = [Column(m, "ours", m) for m in our_labels]
    own_protocol_of = dict(zip(own_runs["label"], own_runs["protocol"]))
    for m in sorted(set(ext["method"]) | set(curves["method"])):
        if m in own_protocol_of:
            columns.append(Column(m, "external", m, own_protocol_of[m]))
            continue
        label = published_label(m)
        columns.append(Column(label if label not in our_labels else f"{label} (external)", "external", m,
                              protocol_of(m)))
    paper = load_paper(args.paper)
    columns += [Column(f"{m} (paper)", "paper", m) for m in PAPER_METHODS]

    # Per-run scores under their column label, for interval estimates and Fig. 3.
    label_of = {(c.kind, c.method): c.label for c in columns}
    run_scores = pd.concat([ours.assign(column=[label_of[("ours", m)] for m in ours["method"]]),
                            ext.assign(column=[label_of[("external", m)] for m in ext["method"]])],
                           ignore_index=True)
    return dict(runset=runset, ext_files=ext_files, curves=curves, ours=ours, ext=ext, notes=notes,
                columns=columns, paper=paper, run_scores=run_scores, own_label_of_run=own_label_of_run)


def collect_and_report(args) -> dict | None:
    """collect(), with bad input and skipped run directories reported on stderr; None on bad input."""
    try:
        data = collect(args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return None
    for s in data["runset"].skipped:
        print(f"skipped {s.path}: {s.reason}", file=sys.stderr)
    return data

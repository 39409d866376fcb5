"""`python -m analysis.table` (`make table`): the paper's Table 1 regenerated from runs.

Writes, under --out (default results/):
    table.md, table.tex, table.csv   mean ± std over seeds per task, method and budget, beside the
                                     paper's own numbers and published DrQ-v2 curves
    table_intervals.csv              IQM and mean with 95% stratified bootstrap CIs across tasks,
                                     and the probability of improvement of each ccfdm / ccfdm_code label
                                     over each other method (Agarwal et al. 2021); also a section of
                                     table.md and table.tex
    table_published.csv              each seed of our runs on a published protocol (drqv2) placed among
                                     the published seeds of that protocol (analysis.external); also a
                                     section of table.md
    generalization.md, .csv          returns under the visual perturbations of ccfdm.generalize, each run's
    figures/generalization.png       mean ratio to its clean return, and the methods compared at the same
                                     clean return (analysis/generalization.py)
    ablations.md, .csv               each ablation beside its base method on the same seeds, with the base's
                                     full spread (analysis/ablation_table.py)
    claims.md, .csv                  the paper's claims, the runs' evidence and a verdict by one rule
                                     (analysis/claims.py)
    compare/<X>-vs-<Y>.md, .csv      each page `make compare` wrote, again from the runs (analysis/compare.py)
    coverage.csv                     the measured coverage of the pages' intervals (a difference of means, a
    figures/coverage.png             six-task mean, one mean), by seed count and distribution (analysis/coverage.py)

    python -m analysis.table
    python -m analysis.table --runs results/runs other/runs --out /tmp/t --no-external
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Mapping

import numpy as np
import pandas as pd

from analysis import (
    BUDGETS,
    DEFAULT_METHODS,
    FOCUS_AGENTS,
    MAX_RETURN,
    SAC_PIXEL_CAVEAT,
    TASKS,
    ablation_table,
    add_input_options,
    check_input_options,
    claims,
    compare,
    coverage,
    generalization,
    is_focus_label,
    stats,
)
from analysis.collect import Column, collect_and_report, paper_cell
from analysis.external import PUBLISHED_COUNTERPART, SPREAD_RULE, against_published, describe_placement, ours_method
from analysis.runs import MIXED_COMPUTE_WHY, describe_platforms, describe_seeds, describe_threads
from ccfdm.harness.benchmark import budget_label
from ccfdm.harness.provenance import DIRTY_MARK

TABLE_COLUMNS = ["task", "method", "env_steps", "mean", "std", "n_seeds", "source", "read_at_env_step",
                 "column", "cell"]
INTERVAL_COLUMNS = ["env_steps", "method", "statistic", "versus", "value", "ci_low", "ci_high",
                    "n_tasks", "n_runs", "tasks", "note"]


# ----------------------------------------------------------------------------- inputs

def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m analysis.table", description=__doc__.split("\n")[0])
    add_input_options(parser, "output directory (default: results/)")
    parser.add_argument("--methods", nargs="+", default=None, metavar="LABEL",
                        help=f"our method columns (default: {' '.join(DEFAULT_METHODS)} plus labels found)")
    args = parser.parse_args(argv)
    check_input_options(parser, args)
    return args


# ----------------------------------------------------------------------------- cells

def _read_at(steps: pd.Series) -> str:
    values = sorted(set(int(s) for s in steps))
    return ";".join(str(v) for v in values)


def build_cells(columns: list[Column], ours: pd.DataFrame, ext: pd.DataFrame,
                paper: pd.DataFrame) -> pd.DataFrame:
    """One row per (column, budget, task): mean, sample std (ddof=1), n_seeds, source."""
    rows = []
    for col in columns:
        for budget in BUDGETS:
            for task in TASKS:
                row = {"task": task, "method": col.method, "env_steps": budget, "column": col.label,
                       "mean": np.nan, "std": np.nan, "n_seeds": 0, "read_at_env_step": ""}
                if col.kind == "paper":
                    mean, std = paper_cell(paper, col.method, task, budget)
                    row.update(source="paper", n_seeds=pd.NA)
                    if not np.isnan(mean):
                        row.update(mean=mean, std=std, read_at_env_step=str(budget))
                else:
                    data = ours if col.kind == "ours" else ext
                    hit = data[(data["method"] == col.method) & (data["task"] == task)
                               & (data["env_steps"] == budget)]
                    if col.kind == "ours":
                        row["source"] = "ours"
                    else:
                        names = sorted(set(hit["origin"])) or ["-"]
                        row["source"] = "external:" + ";".join(names)
                    if len(hit):
                        scores = hit["score"].to_numpy(float)
                        row.update(mean=float(scores.mean()),
                                   std=float(scores.std(ddof=1)) if len(scores) > 1 else np.nan,
                                   n_seeds=len(scores), read_at_env_step=_read_at(hit["read_at_env_step"]))
                row["cell"] = format_cell(row, col.kind, "md")
                rows.append(row)
    return pd.DataFrame(rows, columns=TABLE_COLUMNS)


def format_cell(row: dict, kind: str, style: str) -> str:
    pm = " ± " if style == "md" else r" $\pm$ "
    if pd.isna(row["mean"]):
        return "no run" if kind == "ours" else "-"
    if kind == "paper":
        return f"{row['mean']:.0f}{pm}{row['std']:.0f}"
    std = "n/a" if pd.isna(row["std"]) else f"{row['std']:.0f}"
    text = f"{row['mean']:.0f}{pm}{std} (n={row['n_seeds']})"
    if row["read_at_env_step"] != str(row["env_steps"]):
        text += "†" if style == "md" else r"$^\dagger$"
    return text


# ----------------------------------------------------------------------------- intervals

def _per_task(scores: pd.DataFrame, label: str, budget: int) -> dict[str, np.ndarray]:
    sel = scores[(scores["column"] == label) & (scores["env_steps"] == budget)]
    return {t: sel.loc[sel["task"] == t, "score"].to_numpy(float) / MAX_RETURN
            for t in TASKS if (sel["task"] == t).any()}


def returns_text(per_task: dict[str, np.ndarray]) -> str:
    """Each task's seeds as returns, e.g. 'cartpole_swingup: 427, 733, 736'."""
    return "; ".join(f"{task}: {stats.scores_text(s * MAX_RETURN)}" for task, s in per_task.items())


def rule_note(sides: dict[str, dict[str, np.ndarray]], what: str = "interval") -> str:
    """'' where the interval rule (stats.MIN_SEEDS) allows an interval over these sides (name -> per-task
    normalised scores); else why not, with each side's seeds, e.g.
    'n = 3 < 7 seeds: no interval (cartpole_swingup: 427, 733, 736)'."""
    if stats.supports_interval(*(len(s) for side in sides.values() for s in side.values())):
        return ""
    fewest = [min(len(s) for s in side.values()) for side in sides.values()]
    shown = "; ".join(f"{name + ' ' if name else ''}{returns_text(side)}" for name, side in sides.items())
    return f"{stats.no_interval_why(*fewest, what=what)} ({shown})"


def build_intervals(scores: pd.DataFrame, labels: list[str], focus: list[str],
                    external: Mapping[str, str]) -> tuple[pd.DataFrame, list[str]]:
    """IQM and mean (normalised by 1000) with stratified bootstrap CIs where the interval rule allows one;
    probability of improvement of each `focus` label (a preset of the method under study, or an ablation of one)
    over each label of another method run under this suite's protocol (`external` labels, columns of another
    protocol -> that protocol, never enter it).

    `scores` holds per-run scores with a `column` label (ours and external; the paper gives only
    mean and std, so it cannot enter run-level statistics).
    """
    rows, notes = [], []
    for budget in BUDGETS:
        for label in labels:
            per_task = _per_task(scores, label, budget)
            if not per_task:
                continue
            samples = list(per_task.values())
            note = []
            if len(per_task) < len(TASKS):
                note.append(f"{len(per_task)}/{len(TASKS)} tasks")
            why = rule_note({"": per_task})
            if why:
                note.append(why)
            base = {"env_steps": budget, "method": label, "versus": "", "n_tasks": len(per_task),
                    "n_runs": int(sum(len(s) for s in samples)), "tasks": ";".join(per_task),
                    "note": "; ".join(note)}
            for name, point in (("iqm", stats.iqm(samples)), ("mean", stats.mean_of_task_means(samples))):
                low, high = (np.nan, np.nan) if why else stats.stratified_bootstrap_ci(samples, statistic=name)
                rows.append({**base, "statistic": name, "value": point, "ci_low": low, "ci_high": high})
        if focus:
            improvements, note = improvement_rows(scores, [x for x in labels if x not in external], focus, budget)
            rows += improvements
            notes += [note] if note else []
    return pd.DataFrame(rows, columns=INTERVAL_COLUMNS), notes


def improvement_rows(scores: pd.DataFrame, labels: list[str], focus: list[str], budget: int) -> tuple[list[dict], str]:
    """P(X > Y) with its stratified bootstrap CI at one budget, for each `focus` label X with runs there and each
    label Y of another method, over the tasks both have, where the interval rule allows it (below it the row
    gives the seeds and no P); and a note where no X has a run at that budget."""
    rows = []
    compared = [(x, x_all) for x, x_all in ((x, _per_task(scores, x, budget)) for x in focus) if x_all]
    for x, x_all in compared:
        for label in labels:
            if is_focus_label(label):  # CCFDM labels face each other in the ablation table, not here
                continue
            y_all = _per_task(scores, label, budget)
            common = [t for t in TASKS if t in x_all and t in y_all]
            if not common:
                continue
            xs, ys = [x_all[t] for t in common], [y_all[t] for t in common]
            why = rule_note({"X": {t: x_all[t] for t in common}, "Y": {t: y_all[t] for t in common}},
                            what="P(X > Y)")
            if why:
                value, low, high = np.nan, np.nan, np.nan
            else:
                value = stats.probability_of_improvement(xs, ys)
                low, high = stats.probability_of_improvement_ci(xs, ys)
            rows.append({"env_steps": budget, "method": x, "statistic": "prob_improvement",
                         "versus": label, "value": value, "ci_low": low, "ci_high": high, "n_tasks": len(common),
                         "n_runs": int(sum(len(a) + len(b) for a, b in zip(xs, ys))),
                         "tasks": ";".join(common), "note": why})
    note = "" if compared else (f"{budget_label(budget)}: no finished run of {' or '.join(FOCUS_AGENTS)} (or an "
                                "ablation of one), so no probability of improvement.")
    return rows, note


def _fmt_ci(value: float, low: float, high: float) -> str:
    if pd.isna(value):
        return "-"
    if pd.isna(low):
        return f"{value:.3f}"
    return f"{value:.3f} [{low:.3f}, {high:.3f}]"


# ----------------------------------------------------------------------------- rendering

def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    def esc(s):
        return str(s).replace("|", r"\|")
    lines = ["| " + " | ".join(esc(h) for h in header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return lines


def tex_escape(text: str) -> str:
    table = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
             "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}
    return "".join(table.get(ch, ch) for ch in str(text))


def _tex_table(header: list[str], rows: list[list[str]], blocks: list[int], caption: str,
               notes: list[str] = ()) -> list[str]:
    """A booktabs tabular scaled to the line width (graphicx), its notes under it in the same float;
    `blocks` = row indices before which a \\midrule goes."""
    lines = [r"\begin{table*}[t]", r"\centering", r"\resizebox{\linewidth}{!}{%",
             r"\begin{tabular}{" + "l" * 2 + "c" * (len(header) - 2) + "}", r"\toprule",
             " & ".join(header) + r" \\", r"\midrule"]
    for i, r in enumerate(rows):
        if i in blocks and i > 0:
            lines.append(r"\midrule")
        lines.append(" & ".join(r) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}}", r"\caption{" + caption + "}"]
    if notes:
        lines += [r"\begin{itemize}\footnotesize"] + [r"\item " + n for n in notes] + [r"\end{itemize}"]
    return lines + [r"\end{table*}"]


def tex_quotes(text: str) -> str:
    """'quoted' and "quoted" as LaTeX's typographic quotes."""
    text = re.sub(r'"([^"]*)"', r"``\1''", text)
    return re.sub(r"(?<![\w`])'([^']*)'", r"`\1'", text)


def rules(focus: list[str], external: Mapping[str, str]) -> list[str]:
    """The notes under Table 1; `external`: each external column's label -> its protocol in words."""
    return [
        "Each cell is the mean ± sample standard deviation (ddof=1) over seeds of each run's score, "
        "and n is the number of seeds; '± n/a' means a single seed. A run's score at a step is the mean "
        "return of its evaluation episodes at that step, never a best episode or a maximum over training.",
        "Our runs: a run is averaged in iff its meta.json status is 'finished' and its eval.csv has a row at "
        "exactly that env step (our eval grid hits 100k and 500k exactly). A run trained for 500k also gives "
        "its 100k evaluation; one run per seed (a run trained for exactly that budget is preferred). Runs that "
        "are running, failed, pruned or stopped early are listed below, never averaged in.",
        "'no run': no finished run of that method at that budget. '-': the source does not report that cell "
        "(a '-' in the paper's Table 1, or no published curve for that task).",
        "'(paper)' columns: numbers as printed in the paper's Table 1 (results/reference/paper_table1.csv).",
        SAC_PIXEL_CAVEAT,
        "External columns (published curves in the DrQ-v2 format; the shipped DrQ-v2 curves are included by "
        "default, `--no-external` leaves them out): per seed, the last evaluation at or before the row's env "
        "step (frames, action repeat included); seeds whose curve ends before that step are left out; † marks "
        "a cell read before the exact step. The shipped DrQ-v2 curves evaluate every 20k frames, so 100k and "
        "500k are read exactly. They ran another protocol, which their header names (the notes below spell it "
        "out), so they are a reference beside our cells, not a like-for-like column.",
        *(f"Column {label}: {protocol}." for label, protocol in external.items()),
        "Interval estimates (Agarwal et al. 2021): scores normalised by 1000; IQM = 25% trimmed mean of all "
        "runs pooled over the tasks a method has; mean = mean over tasks of the per-task mean; 95% percentile "
        f"stratified bootstrap CIs ({stats.N_RESAMPLES} resamples of runs within each task, seed {stats.SEED}); "
        f"no interval where some task has fewer than {stats.MIN_SEEDS} seeds (the row lists the seeds). "
        "Aggregates over different task sets are not directly "
        "comparable (see 'Tasks'). The paper's columns have no per-run data and are not in this section."
        + (" Probability of improvement P(X > Y) = Mann-Whitney U / (n_x n_y) per task, averaged over the tasks "
           f"both have, shown under the same rule; X is each label of {' or '.join(FOCUS_AGENTS)} with runs "
           "(ablations included), Y each label of another method of this suite (published curves of another "
           "protocol are not compared)." if focus else ""),
    ]


def table_rows(columns: list[Column], cells: pd.DataFrame):
    """The cells of Table 1 as rows, for Markdown and LaTeX; `blocks`: the first row of each budget."""
    labels = [c.label for c in columns]
    kinds = {c.label: c.kind for c in columns}
    md_rows, tex_rows, blocks = [], [], []
    for budget in BUDGETS:
        blocks.append(len(md_rows))
        for task in TASKS:
            sel = cells[(cells["env_steps"] == budget) & (cells["task"] == task)].set_index("column")
            md_rows.append([budget_label(budget), task] + [sel.loc[c, "cell"] for c in labels])
            tex_rows.append([budget_label(budget), tex_escape(task)]
                            + [format_cell(sel.loc[c].to_dict(), kinds[c], "tex") for c in labels])
    return ["Env steps", "Task"] + labels, md_rows, tex_rows, blocks


IV_HEADER = ["Env steps", "Method", "Tasks", "Runs", "IQM [95% CI]", "Mean [95% CI]", "Note"]
INTERVAL_RULE = (f"The rule of every results page: an interval, a probability of improvement or a verdict is "
                 f"shown only where each side has at least {stats.MIN_SEEDS} seeds on every task it covers, the "
                 f"fewest at which the pages' interval of a difference of means ({stats.DIFFERENCE_METHOD}) was "
                 f"measured to cover within {100 * stats.COVERAGE_TOLERANCE:.0f} points of "
                 f"{100 * stats.CONFIDENCE:.0f}% on normal and on bimodal seeds (`results/claims.md`, "
                 f"`results/coverage.csv`); below it the row lists the seeds instead. The across-task aggregates "
                 f"below keep the stratified percentile bootstrap of Agarwal et al. 2021, whose coverage is not "
                 f"measured here.")


def interval_rows(intervals: pd.DataFrame, external: Mapping[str, str]):
    """IQM / mean rows (text cells) of this suite's labels and of the external columns (`external`: label -> its
    protocol, another one), and the probability-of-improvement header and rows."""
    ours_rows, external_rows = [], []
    for (budget, method), g in intervals[intervals["statistic"] != "prob_improvement"].groupby(
            ["env_steps", "method"], sort=False):
        g = g.set_index("statistic")
        note = g.loc["iqm", "note"] or ""
        if method in external:
            note = "; ".join(part for part in (external[method], note) if part)
        (external_rows if method in external else ours_rows).append(
            [budget_label(budget), method, str(g.loc["iqm", "n_tasks"]), str(g.loc["iqm", "n_runs"]),
             _fmt_ci(*g.loc["iqm", ["value", "ci_low", "ci_high"]]),
             _fmt_ci(*g.loc["mean", ["value", "ci_low", "ci_high"]]), note])
    poi = intervals[intervals["statistic"] == "prob_improvement"]
    poi_header = ["Env steps", "X", "Y", "P(X > Y) [95% CI]", "Tasks", "Note"]
    poi_rows = [[budget_label(r.env_steps), r.method, r.versus, _fmt_ci(r.value, r.ci_low, r.ci_high),
                 str(r.n_tasks), r.note] for r in poi.itertuples()]
    return ours_rows, external_rows, poi_header, poi_rows


def _mixed_cells(runs: pd.DataFrame, column: str, describe) -> list[str]:
    """One line per task/method/budget whose finished seeds differ in `column`: each value's seeds, described."""
    out = []
    for (task, method, budget), g in runs[runs["status"] == "finished"].groupby(["task", "method", "budget"],
                                                                                sort=True):
        if g[column].nunique() < 2:
            continue
        parts = [f"{describe_seeds(s['seed'])} {describe(v)}" for v, s in g.groupby(column, sort=True)]
        out.append(f"{task} / {method} ({budget_label(budget)}): " + "; ".join(parts))
    return out


def thread_notes(runs: pd.DataFrame) -> list[str]:
    """Cells whose finished seeds trained at more than one CPU thread count (unknown counts left out)."""
    return _mixed_cells(runs[runs["threads"].notna()], "threads", describe_threads)


def platform_notes(runs: pd.DataFrame) -> list[str]:
    """Cells whose finished seeds trained on more than one CPU platform, a run that recorded none among them."""
    return _mixed_cells(runs, "platforms", describe_platforms)


def published_check_md(published: pd.DataFrame) -> list[str]:
    """table.md's section on our runs of a published protocol: one line per seed, by SPREAD_RULE."""
    md = ["### This suite's runs on a published protocol, against its published seeds", "",
          "A check of the harness, not a comparison of methods: one line per seed and budget. " + SPREAD_RULE, ""]
    md += [f"- {budget_label(r.env_steps)}, {r.task}: {describe_placement(r)}" for r in published.itertuples()]
    placed = {ours_method(label) for label in published["label"]}
    md += [f"- No finished `{agent}` run at a budget of a task with published {theirs} curves yet."
           for agent, theirs in PUBLISHED_COUNTERPART.items() if agent not in placed]
    return md + [""]


def render_md(columns, cells, intervals, interval_notes, runset, notes, missing, focus, no_runs, ext_files,
              external: Mapping[str, str], published: pd.DataFrame) -> str:
    """results/table.md: Table 1, the interval estimates, the rules, and every run left out and why."""
    md = ["# Table 1: DMC scores at 100k and 500k environment steps", "",
          "Generated by `python -m analysis.table` from the run records; do not edit by hand.", ""]
    if no_runs:
        md += ["**No finished runs found**: our columns are empty ('no run'); the paper's columns and "
               "published curves are shown for reference.", ""]
    if ext_files:
        md += ["External curves: " + ", ".join(f"`{f.name}`" for f in ext_files) + ".", ""]
    header, md_rows, _, _ = table_rows(columns, cells)
    md += ["## Mean ± std over seeds", ""] + _md_table(header, md_rows) + [""]

    iv_md, ext_md, poi_header, poi_md = interval_rows(intervals, external)
    md += ["## Interval estimates (Agarwal et al. 2021)", "",
           "Normalised score (return / 1000), across tasks, of this suite's runs. " + INTERVAL_RULE, ""]
    md += (_md_table(IV_HEADER, iv_md) if iv_md else ["No per-run data at 100k or 500k."]) + [""]
    if ext_md:
        md += ["### Published curves, another protocol", "",
               "A reference only: these curves ran another protocol (the note names it), so they enter no "
               "probability of improvement.", ""] + _md_table(IV_HEADER, ext_md) + [""]
    md += published_check_md(published)
    if not focus:
        md += ["Probability of improvement skipped: no finished run of "
               + " or ".join(f"`{a}`" for a in FOCUS_AGENTS) + " (or an ablation of one).", ""]
    else:
        md += ["### Probability of improvement", "",
               "Against this suite's other methods only, under the rule above: below it the row gives each side's "
               "seeds and no P(X > Y).", ""]
        md += (_md_table(poi_header, poi_md) if poi_md else ["No method to compare with."]) + [""]
    md += [f"- {n}" for n in interval_notes] + ([""] if interval_notes else [])

    md += ["## Notes", ""] + [f"{i}. {r}" for i, r in enumerate(rules(focus, external), 1)] + [""]
    if notes:
        md += ["## Runs not averaged in", ""] + [f"- {n}" for n in notes] + [""]
    if runset.skipped:
        md += ["## Skipped (bad input, never averaged in)", ""]
        md += [f"- `{s.path}`: {s.reason}" for s in runset.skipped] + [""]
    commits = runset.runs["commits"].fillna("")
    several = runset.runs[commits.str.contains(";") | commits.str.contains(DIRTY_MARK, regex=False)]
    if len(several):
        md += ["## Runs trained across more than one commit or from a changed tree", "",
               "Each resumed under another commit of the suite (meta.json `segments`). Between clean commits, "
               "`tests/ccfdm/test_determinism.py` pins what each agent computes: a resume across commits is valid "
               "while an agent's pinned values are unchanged, and this page does not check that. '(dirty)': a "
               "segment ran from a tree whose code differed from that commit (records, docs and Markdown files do "
               "not count) and no record holds the diff, so nothing shows what that segment's agent computed.",
               ""]
        md += [f"- `{r.path}`: {r.commits.replace(';', ', ')}"
               + ("; nothing shows the math of its dirty segments" if DIRTY_MARK in r.commits else "")
               for r in several.itertuples()] + [""]
    threads, platforms = thread_notes(runset.runs), platform_notes(runset.runs)
    if threads or platforms:
        md += ["## Cells whose seeds trained at different CPU thread counts or on different CPU platforms", "",
               f"{MIXED_COMPUTE_WHY}, so such seeds differ in their summation order, not in their config.",
               ""] + [f"- threads: {n}" for n in threads] + [f"- CPU platform: {n}" for n in platforms] + [""]
    outside = runset.runs[~runset.runs["task"].isin(TASKS)]
    if len(outside):
        md += [f"{len(outside)} run(s) on tasks outside Table 1 are not shown: "
               + ", ".join(sorted(set(outside["task"]))) + ".", ""]
    if missing:
        md += ["## Cells with no run yet", "", "One command per method fills its empty cells (a 500k run also "
               "gives the 100k cell):", "", "```"] + missing + ["```", ""]
    return "\n".join(md) + "\n"


def render_tex(columns, cells, intervals, runset, notes, focus, external: Mapping[str, str]) -> str:
    """results/table.tex: this suite's columns and the paper's as two tables (each fits a page), the interval
    estimates and the probability of improvement; the rules and left-out runs as notes."""
    labels = [c.label for c in columns]
    kinds = {c.label: c.kind for c in columns}
    _, _, tex_rows, blocks = table_rows(columns, cells)
    iv_md, ext_md, poi_header, poi_md = interval_rows(intervals, external)
    iv_tex = [[tex_escape(c) for c in row] for row in iv_md + ext_md]
    tex = ["% Generated by `python -m analysis.table`; do not edit by hand.",
           "% Requires \\usepackage{booktabs,graphicx}."]
    caption = (r"Mean $\pm$ sample std over seeds (n seeds) of the evaluation return at exactly 100k and 500k "
               r"environment steps. ``no run'': no finished run yet; ``-'': not reported by that source; "
               r"$^\dagger$: read at the last evaluation before that step.")
    notes_tex = [tex_quotes(tex_escape(r.replace("`", ""))) for r in rules(focus, external)]
    notes_tex += [tex_quotes(tex_escape(n)) for n in notes]
    notes_tex += ["skipped: " + tex_escape(f"{s.path}: {s.reason}") for s in runset.skipped]
    for part, title in ((lambda c: kinds[c] != "paper", "This suite's runs and published curves. "),
                        (lambda c: kinds[c] == "paper", "The CCFDM paper's Table 1. ")):
        idx = [i for i, c in enumerate(labels) if part(c)]
        rows = [r[:2] + [r[2 + i] for i in idx] for r in tex_rows]
        tex += [""] + _tex_table([r"Env steps", "Task"] + [tex_escape(labels[i]) for i in idx], rows, blocks,
                                 title + caption, notes_tex if kinds[labels[idx[0]]] != "paper" else [])
    if iv_tex:
        tex += [""] + _tex_table([tex_escape(h) for h in IV_HEADER], iv_tex, [len(iv_md)], r"IQM and mean normalised "
                                 r"score (return / 1000) across tasks with 95\% stratified bootstrap "
                                 r"confidence intervals (Agarwal et al.\ 2021) where every task has at least "
                                 + str(stats.MIN_SEEDS) + r" seeds; published curves of another protocol last.")
    if poi_md:
        tex += [""] + _tex_table([tex_escape(h) for h in poi_header], [[tex_escape(c) for c in r] for r in poi_md],
                                 [], r"Probability of improvement (Agarwal et al.\ 2021).")
    return "\n".join(tex).replace("±", r"$\pm$").replace("†", r"$^\dagger$") + "\n"


# ----------------------------------------------------------------------------- main

def missing_commands(empty: pd.DataFrame) -> list[str]:
    """One `make reproduce` per method (and budget) for the cells with no run: a 500k run also fills the
    100k cell of its task, so tasks missing at 500k get one 500k command and the rest a 100k one."""
    lines = []
    for method in dict.fromkeys(empty["method"]):
        cells = empty[empty["method"] == method]
        at = {b: [t for t in TASKS if ((cells["task"] == t) & (cells["env_steps"] == b)).any()] for b in BUDGETS}
        big, small = max(BUDGETS), min(BUDGETS)
        rest = [t for t in at[small] if t not in at[big]]
        for budget, tasks in ((big, at[big]), (small, rest)):
            if tasks:
                lines.append(f"make reproduce METHODS={method} TASKS={','.join(tasks)} BUDGET={budget}")
    return lines


def main(argv=None) -> int:
    args = parse_args(argv)
    data = collect_and_report(args)
    if data is None:
        return 2
    runset, columns, ours = data["runset"], data["columns"], data["ours"]

    cells = build_cells(columns, ours, data["ext"], data["paper"])
    labels = [c.label for c in columns if c.kind != "paper"]
    focus = [label for label in labels if is_focus_label(label) and (ours["method"] == label).any()]
    external = {c.label: c.protocol for c in columns if c.kind == "external"}
    intervals, interval_notes = build_intervals(data["run_scores"], labels, focus, external)
    no_runs = ours.empty
    our_cells = cells[cells["source"] == "ours"]
    missing = missing_commands(our_cells[our_cells["n_seeds"] == 0])
    published = against_published(data["ext"])
    md = render_md(columns, cells, intervals, interval_notes, runset, data["notes"], missing, focus, no_runs,
                   data["ext_files"], external, published)
    tex = render_tex(columns, cells, intervals, runset, data["notes"], focus, external)

    args.out.mkdir(parents=True, exist_ok=True)
    paths = {name: args.out / name for name in ("table.md", "table.tex", "table.csv", "table_intervals.csv",
                                                 "table_published.csv")}
    paths["table.md"].write_text(md)
    paths["table.tex"].write_text(tex)
    cells.to_csv(paths["table.csv"], index=False)
    intervals.to_csv(paths["table_intervals.csv"], index=False)
    published.to_csv(paths["table_published.csv"], index=False)

    gen_paths = generalization.report(args.runs, args.out, args.out / "figures")
    gen_paths += ablation_table.report(ours, runset.runs, args.out)
    coverage_record, coverage_paths = coverage.report(args.out, args.out / "figures")
    gen_paths += coverage_paths
    gen_paths += claims.report(ours, data["paper"], generalization.load(args.runs)[0], coverage_record, args.out)
    gen_paths += compare.rewrite_pages(ours, data["paper"], args.out, coverage.summary_text(coverage_record))
    used = ours["origin"].nunique()
    print(f"wrote {', '.join(str(p) for p in [*paths.values(), *gen_paths])}")
    print(f"runs: {used} averaged in, {len(data['notes'])} not averaged in (see notes), "
          f"{len(runset.skipped)} skipped as bad input; external files: {len(data['ext_files'])}; "
          f"{int((our_cells['n_seeds'] == 0).sum())} cells with no run")
    if no_runs:
        of = f"of {', '.join(args.methods)} " if args.methods else ""
        print(f"no finished runs {of}under {' '.join(str(r) for r in args.runs)}: "
              "wrote the table with the paper's columns and empty cells")
    return 0


if __name__ == "__main__":
    sys.exit(main())

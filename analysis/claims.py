"""The claims ledger (part of `make table`): each claim the CCFDM paper makes, in its words and scope, the
suite's evidence from the committed runs, the paper's own Table 1 held to the same rule, and a verdict.

A claim compares CCFDM (X) with another method or with one of its own ablations (Y). CCFDM is each of this
suite's presets of it (`ccfdm`: the paper's Algorithm 1; `ccfdm_code`: the official code, which produced the
paper's numbers); a verdict is per preset, never pooled across them. A claim keeps the paper's scope:

    every_task   "in all tasks": a verdict per task and budget (analysis.verdict.cell); the claim is supported
                 on a preset when all of the 12 cells (six tasks at two budgets) are, contradicted when any is
    aggregate    a claim of the six-task mean (the paper's Fig. 3): a verdict per budget on the mean of task
                 means (analysis.verdict.aggregate); supported when both budgets are, contradicted when either is
    any          a claim the paper makes of no task in particular (an ablation's, generalization): supported
                 (contradicted) when some cell is and none says the opposite

Each row and each claim counts its cells: supported on k, contradicted on j, undecided on u, untested on the
rest. The rule of one comparison, the relative threshold of "matches" and the power estimate of seeds-needed are
analysis.verdict's. Where both sides are one agent on the same seeds (an ablation against its base, or two
ablations of one preset), they are read on the seeds both have and paired.

Writes results/claims.md and results/claims.csv.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import BUDGETS, FOCUS_AGENTS, PAPER_COLUMN_OF, SAC_PIXEL_CAVEAT, TASKS, coverage, stats, verdict
from analysis.collect import paper_cell
from analysis.generalization import per_run_scores
from ccfdm.harness.benchmark import budget_label

SCOPES = {"every_task": len(TASKS) * len(BUDGETS), "aggregate": len(BUDGETS), "any": len(TASKS) * len(BUDGETS)}
AGGREGATE_TASK = "six-task mean"  # the task column of an aggregate row

COLUMNS = ["claim", "preset", "scope", "env_steps", "task", "x", "y", "relation", "paired", "n_x", "n_y", "x_seeds",
           "y_seeds", "x_mean", "y_mean", "statistic", "ci_low", "ci_high", "prob", "verdict", "seeds_needed",
           "gap_source", "paper_x_mean", "paper_x_sd", "paper_y_mean", "paper_y_sd", "paper_statistic",
           "paper_verdict", "paper_direction", "paper_seeds_needed"]


@dataclass(frozen=True)
class Claim:
    key: str
    short: str  # the claim in a few words, for the summary
    words: str  # the paper's words
    where: str  # where the paper says it (ccfdm-paper.tex)
    versus: str  # the other side: a method label of this suite, or "+<ablation>" of the preset itself
    relation: str  # "beats" or "matches" (analysis.verdict.RELATIONS)
    scope: str  # "every_task", "aggregate" or "any" (module docstring)
    scores: str = "return"  # "return" (evaluation at the budget) or "generalization" (analysis.generalization)
    presets: tuple[str, ...] = FOCUS_AGENTS  # the presets the claim is tested on
    under_study: str = ""  # X: the preset itself, or "+<ablation>" of it
    differs_in: str = ""  # what the two sides' configs differ in, where that is not the name of Y alone
    note: str = ""  # what a reader must know to read the rows

    def sides(self, preset: str) -> tuple[str, str]:
        """(X, Y): the preset (or its ablation under study) and the other side."""
        y = preset + self.versus if self.versus.startswith("+") else self.versus
        return preset + self.under_study, y

    @property
    def paired(self) -> bool:
        """Both sides are the preset's own runs (an ablation on either side): read on the same seeds, paired."""
        return self.versus.startswith("+")

    @property
    def paper_versus(self) -> str | None:
        """The other side's column in the paper's Table 1; None where the paper prints no number of the claim's
        comparison (an ablation, a generalization score)."""
        if self.scores != "return" or self.under_study or self.paired:
            return None
        return PAPER_COLUMN_OF.get(self.versus)


CLAIMS = (
    Claim("beats_curl", "beats SAC-CURL in all tasks", "CCFDM significantly improved performance over the "
          "baselines: SAC-CURL, PlaNet, SAC-AE, SAC-Pixel in all tasks", "Sec. V-B (Experiment result); Table 1",
          "curl", "beats", "every_task"),
    Claim("beats_sac_pixel", "beats SAC-Pixel in all tasks", "CCFDM significantly improved performance over the "
          "baselines: ... SAC-Pixel in all tasks", "Sec. V-B (Experiment result); Table 1", "sac_pixel",
          "beats", "every_task", note=SAC_PIXEL_CAVEAT),
    Claim("nearly_sac_state", "nearly reaches SAC-State (six-task mean)", "CCFDM nearly reaches the performance "
          "of learning from the state indicated by performance of the SAC State", "Sec. V-B (Experiment result); "
          "Fig. 3 (averaged over six tasks)", "sac_state", "matches", "aggregate"),
    Claim("matches_drq", "matches DrQ in each task", "CCFDM achieves state-of-the-art performance on four out of "
          "six tasks and just below DrQ on the Finger-Spin and the Cheetah-Run; CCFDM matches state-of-the-art "
          "performance of DrQ", "Sec. V-B; Table 1 caption; Fig. 4 caption", "drq", "matches", "every_task"),
    Claim("curiosity_helps", "curiosity helps", "introduce simple but effective curiosity module which can utilize "
          "existing FDM to achieve better exploration", "Sec. I, contribution (ii)", "+no_curiosity", "beats",
          "any", differs_in="the intrinsic reward alone"),
    # X and Y differ in the FDM alone: both without curiosity, the same schedule and contrastive weight (1.0 in
    # all), the FDM's InfoNCE term against CURL's InfoNCE of o against another crop of o (docs/presets.md).
    Claim("fdm_helps", "the FDM helps the encoder", "incorporating a forward dynamics model into contrastive "
          "learning framework helps IE capture both spatial and temporal information in order to improve IE "
          "learning", "Sec. VI (Conclusion); Sec. I, contribution (i)", "+no_fdm", "beats", "any",
          under_study="+no_curiosity",
          differs_in="the forward model alone: both without curiosity, at the same contrastive weight and schedule; "
          "X's InfoNCE predicts the next observation's key with the FDM (`ccfdm_code`: 0.8 FDM term + 0.2 CURL term), "
          "Y's contrasts o with another crop of o, as CURL does, at the whole weight"),
    # The paper preset trains at batch 512 and its batch_size_128 ablation at 128; the official code's preset
    # trains at 128 already, so only the paper preset tests this claim.
    Claim("larger_batch_helps", "batch 512 beats batch 128", "the larger batch size gives better performance",
          "Sec. V-C (Discussion)", "+batch_size_128", "beats", "any", presets=("ccfdm",),
          differs_in="the batch alone (512 against 128)"),
    Claim("generalizes_better", "generalizes better than SAC-CURL", "CCFDM improves feature representation "
          "learning in terms of data-efficiency and generalization ... compared to recent state-of-the-art methods "
          "(the paper reports no generalization measurement)", "Abstract; Sec. I; Sec. VI", "curl", "beats",
          "any", scores="generalization",
          note="A run's generalization score falls as its clean return rises (a floor under the perturbed "
          "returns), so a difference of raw scores partly restates the clean scores; `results/generalization.md` "
          "also compares the methods at the same clean return."),
)

VERDICT_RULE = (
    f"The rule: a row compares CCFDM (X: each preset, never pooled) with the claim's other side (Y) on one task "
    f"and budget, or, for a claim of the six-task mean (the paper's Fig. 3), on the mean of task means at one "
    f"budget. Its statistic is {verdict.RELATION_RULE}. It is **untested** where a side has no finished run (on "
    f"some task, for the six-task mean); **undecided** where a side has fewer than {stats.MIN_SEEDS} seeds (the "
    f"pages' interval rule: the fewest seeds at which the interval's coverage was measured near nominal) or where "
    f"the 95% interval of the statistic holds 0: {stats.DIFFERENCE_METHOD} for independent seeds, the "
    f"{stats.PAIRED_METHOD} of the per-seed differences where both sides are one agent on the same seeds (an "
    f"ablation), the {stats.AGGREGATE_METHOD} for the six-task mean; **supported** where that interval lies above "
    f"0, **contradicted** where it lies below. {stats.DIFFERENCE_SIGN}. A claim keeps the paper's scope, per "
    f"preset: one made of all tasks is supported when all {SCOPES['every_task']} task x budget cells are, "
    f"contradicted when any is; one of the six-task mean is supported when both budgets are, contradicted when "
    f"either is; another is supported (contradicted) when some cell is and none says the opposite; else "
    f"undecided (untested where no cell is tested).")
PAPER_RULE = (
    f"The paper's own numbers under the same rule: from its Table 1 (mean ± sd of {verdict.PAPER_SEEDS} seeds a "
    f"side), the same statistic, its verdict by the same rule ({verdict.PAPER_SEEDS} seeds a side are below the "
    f"rule's {stats.MIN_SEEDS}: undecided), whether the paper's own means point for or against its claim, and the "
    f"seeds a side its own gap and spread would need.")


def side_scores(scores: pd.DataFrame, label: str, task: str, budget: int) -> pd.Series:
    """One side of a comparison: a method's scores on one task at one budget, by seed."""
    sel = scores[(scores["method"] == label) & (scores["task"] == task) & (scores["env_steps"] == budget)]
    return sel.set_index("seed")["score"].sort_index()


def _variance(x: pd.Series, y: pd.Series, paper_x: tuple, paper_y: tuple, factor: float) -> float:
    """s_x^2 + c^2 s_y^2 of the power estimate: each side's seed sd, else the paper's, else the other side's."""
    sd_x = float(x.std(ddof=1)) if len(x) > 1 else paper_x[1]
    sd_y = float(y.std(ddof=1)) if len(y) > 1 else paper_y[1]
    sd_x, sd_y = (sd_y if pd.isna(sd_x) else sd_x), (sd_x if pd.isna(sd_y) else sd_y)
    return sd_x ** 2 + factor ** 2 * sd_y ** 2


def _seeds_needed(result: dict, variance: float, paper: dict) -> tuple[float, str]:
    if result["verdict"] == "untested":
        return np.nan, ""
    if not pd.isna(paper["paper_statistic"]):
        return verdict.seeds_needed(variance, paper["paper_statistic"]), "paper gap"
    return verdict.seeds_needed(variance, abs(result["statistic"])), "observed gap"


def _paper_sides(claim: Claim, paper: pd.DataFrame, tasks, budget: int) -> tuple[list, list]:
    if claim.paper_versus is None:
        return [], []
    return ([paper_cell(paper, "CCFDM", t, budget) for t in tasks],
            [paper_cell(paper, claim.paper_versus, t, budget) for t in tasks])


def comparison_row(x: pd.Series, y: pd.Series, relation: str, paired: bool, paper_x=(), paper_y=()) -> dict:
    """One task and budget of X against Y (each a Series of scores by seed), with the paper's (mean, sd) of
    each side where it has them: the fields of a ledger row from x_seeds on (COLUMNS)."""
    variance = _variance(x, y, paper_x or (np.nan, np.nan), paper_y or (np.nan, np.nan), verdict.RELATIONS[relation])
    if paired and len(x) and len(y):  # like with like: the seeds both have
        common = x.index.intersection(y.index)
        x, y = x.loc[common], y.loc[common]
    result = verdict.cell(x.to_numpy(float), y.to_numpy(float), relation, paired=paired)
    paper = verdict.paper_comparison([paper_x] if paper_x else [], [paper_y] if paper_y else [], relation)
    needed, source = _seeds_needed(result, variance, paper)
    return {"n_x": len(x), "n_y": len(y), "x_seeds": ";".join(f"{v:.4g}" for v in x),
            "y_seeds": ";".join(f"{v:.4g}" for v in y), "x_mean": x.mean() if len(x) else np.nan,
            "y_mean": y.mean() if len(y) else np.nan, **result, "seeds_needed": needed, "gap_source": source,
            "paper_x_mean": paper_x[0] if paper_x else np.nan, "paper_x_sd": paper_x[1] if paper_x else np.nan,
            "paper_y_mean": paper_y[0] if paper_y else np.nan, "paper_y_sd": paper_y[1] if paper_y else np.nan,
            **paper}


def aggregate_row(xs: list[pd.Series], ys: list[pd.Series], relation: str, paper_x=(), paper_y=()) -> dict:
    """The six-task mean at one budget (one Series of scores by seed per task and side)."""
    c = verdict.RELATIONS[relation]
    result = verdict.aggregate([s.to_numpy(float) for s in xs], [s.to_numpy(float) for s in ys], relation)
    paper = verdict.paper_comparison(list(paper_x), list(paper_y), relation)
    blank = (np.nan, np.nan)
    variance = np.mean([_variance(x, y, px, py, c) for x, y, px, py in
                        zip(xs, ys, paper_x or [blank] * len(xs), paper_y or [blank] * len(ys))]) / len(xs)
    needed, source = _seeds_needed(result, variance, paper)
    means = {side: ";".join(f"{s.mean():.4g}" if len(s) else "" for s in series) for side, series in
             (("x", xs), ("y", ys))}
    tested = [s for s in xs + ys if len(s)]
    return {"n_x": min((len(s) for s in xs), default=0), "n_y": min((len(s) for s in ys), default=0),
            "x_seeds": means["x"], "y_seeds": means["y"],
            "x_mean": stats.mean_of_task_means(xs) if len(tested) == len(xs) + len(ys) else np.nan,
            "y_mean": stats.mean_of_task_means(ys) if len(tested) == len(xs) + len(ys) else np.nan,
            **result, "seeds_needed": needed, "gap_source": source,
            "paper_x_mean": np.mean([m for m, _ in paper_x]) if paper_x else np.nan, "paper_x_sd": np.nan,
            "paper_y_mean": np.mean([m for m, _ in paper_y]) if paper_y else np.nan, "paper_y_sd": np.nan, **paper}


def evidence_rows(claim: Claim, scores: pd.DataFrame, paper: pd.DataFrame) -> list[dict]:
    """Per preset, the cells of the claim's scope where a side has a run (the rest: untested)."""
    rows = []
    for preset in claim.presets:
        x_label, y_label = claim.sides(preset)
        own = [x_label, y_label] if claim.paired else [x_label]
        if not scores["method"].isin(own).any():  # a preset with no run has no row
            continue
        head = {"claim": claim.key, "preset": preset, "scope": claim.scope, "x": x_label, "y": y_label,
                "relation": claim.relation, "paired": claim.paired}
        for budget in BUDGETS:
            xs = [side_scores(scores, x_label, t, budget) for t in TASKS]
            ys = [side_scores(scores, y_label, t, budget) for t in TASKS]
            if claim.scope == "aggregate":
                if any(len(s) for s in xs + ys):
                    rows.append({**head, "env_steps": budget, "task": AGGREGATE_TASK,
                                 **aggregate_row(xs, ys, claim.relation, *_paper_sides(claim, paper, TASKS, budget))})
                continue
            for task, x, y in zip(TASKS, xs, ys):
                if len(x) or len(y):
                    paper_x, paper_y = _paper_sides(claim, paper, [task], budget)
                    rows.append({**head, "env_steps": budget, "task": task,
                                 **comparison_row(x, y, claim.relation, claim.paired, *paper_x, *paper_y)})
    return rows


def claim_verdict(claim: Claim, count: dict[str, int]) -> str:
    """A preset's verdict of the claim from the counts of its scope's cells (module docstring)."""
    cells = SCOPES[claim.scope]
    if count["untested"] == cells:
        return "untested"
    if claim.scope == "any":
        if count["supported"] and not count["contradicted"]:
            return "supported"
        if count["contradicted"] and not count["supported"]:
            return "contradicted"
        return "undecided"
    if count["contradicted"]:
        return "contradicted"
    return "supported" if count["supported"] == cells else "undecided"


def preset_counts(claim: Claim, rows: pd.DataFrame, preset: str) -> dict[str, int]:
    mine = rows[(rows["preset"] == preset) & (rows["verdict"] != "untested")]
    return verdict.counts(mine["verdict"], SCOPES[claim.scope])


def paper_cells(claim: Claim, paper: pd.DataFrame) -> list[tuple[str, dict, float, float]]:
    """The paper's own Table 1 on the claim's cells by the same rule: (where, its comparison, CCFDM's mean, the
    other side's mean) per cell where the paper prints both; none where it prints no number for the other side."""
    if claim.paper_versus is None:
        return []
    cells = []
    for budget in BUDGETS:
        groups = [TASKS] if claim.scope == "aggregate" else [[t] for t in TASKS]
        for tasks in groups:
            x, y = _paper_sides(claim, paper, tasks, budget)
            result = verdict.paper_comparison(x, y, claim.relation)
            if result["paper_verdict"]:
                where = f"{budget_label(budget)} {AGGREGATE_TASK if len(tasks) > 1 else tasks[0]}"
                cells.append((where, result, np.mean([m for m, _ in x]), np.mean([m for m, _ in y])))
    return cells


def paper_summary(claim: Claim, paper: pd.DataFrame) -> str:
    """The paper's own numbers in the summary: its verdicts' counts and how often its means are against."""
    cells = paper_cells(claim, paper)
    if not cells:
        return "no number"
    count = verdict.counts([r["paper_verdict"] for _, r, *_ in cells], SCOPES[claim.scope])
    against = sum(r["paper_direction"] == "against" for _, r, *_ in cells)
    return f"{verdict.counts_text(count, SCOPES[claim.scope])}; its means against on {against}"


def paper_line(claim: Claim, paper: pd.DataFrame) -> str:
    """The paper's own Table 1 on the claim's cells, by the same rule, with the cells its means are against."""
    cells = paper_cells(claim, paper)
    if not cells:
        return "The paper prints no number for this comparison: nothing of its own to hold to the rule."
    name = verdict.statistic_name(claim.relation)
    count = verdict.counts([r["paper_verdict"] for _, r, *_ in cells], SCOPES[claim.scope])
    against = [f"{where} ({mx:.0f} against {my:.0f}, {name} = {r['paper_statistic']:.0f})"
               for where, r, mx, my in cells if r["paper_direction"] == "against"]
    return (f"The paper's own Table 1 by the same rule (CCFDM against {claim.paper_versus}, "
            f"{verdict.PAPER_SEEDS} seeds a side): {verdict.counts_text(count, SCOPES[claim.scope])} cells; its "
            f"own means point against the claim on {len(against)} of {len(cells)}"
            + (f": {'; '.join(against)}." if against else "."))


def _n(x: float, digits: int = 0) -> str:
    return "-" if pd.isna(x) else f"{x:.{digits}f}"


def _seeds(text: str, digits: int) -> str:
    """A row's recorded seeds (';'-joined) as the pages show them, e.g. 'n = 3: 733, 427, 736'."""
    return stats.seeds_text([float(v) for v in text.split(";")], digits) if text else "no run"


def _task_means(text: str, n: int) -> str:
    """An aggregate row's task means (';'-joined, '' for a task with no run)."""
    means = text.split(";")
    have = sum(1 for m in means if m)
    return f"{have} of {len(means)} tasks" + (f", n >= {n} each" if have == len(means) else "")


def tested_cells(rows: pd.DataFrame) -> int:
    """The cells of a claim's scope where some row (any preset) is tested."""
    tested = rows[rows["verdict"] != "untested"]
    return len(set(zip(tested["env_steps"], tested["task"])))


def agreement_rows(scores: pd.DataFrame, paper: pd.DataFrame) -> list[dict]:
    """Each preset's cells beside the paper's CCFDM number: agrees where its mean's 95% one-sample t-interval
    (from stats.ONE_MEAN_MIN_SEEDS seeds) holds the paper's mean, differs where it does not, undecided below."""
    rows = []
    for preset in FOCUS_AGENTS:
        for budget in BUDGETS:
            for task in TASKS:
                ours = side_scores(scores, preset, task, budget)
                paper_mean, paper_sd = paper_cell(paper, "CCFDM", task, budget)
                if ours.empty:
                    continue
                low = high = np.nan
                said = "undecided"
                if stats.supports_mean_interval(len(ours)):
                    low, high = (float(v) for v in stats.mean_interval(ours.to_numpy(float)))
                    said = "agrees" if low <= paper_mean <= high else "differs"
                rows.append({"preset": preset, "env_steps": budget, "task": task, "n": len(ours),
                             "seeds": ours.to_numpy(float), "mean": ours.mean(), "ci_low": low, "ci_high": high,
                             "paper_mean": paper_mean, "paper_sd": paper_sd,
                             "difference": ours.mean() - paper_mean, "verdict": said})
    return rows


def evidence_table(rows: pd.DataFrame, relation: str, digits: int = 0, sides: bool = True) -> list[str]:
    """Comparison rows (COLUMNS) as a markdown table, scores to `digits` decimals; `sides`: with the X and Y
    columns (a page of one pair leaves them out)."""
    name = verdict.statistic_name(relation)
    prob = "P(X > Y)" if name == "X - Y" else f"P({name.replace(' - ', ' > ')})"
    head = ["Env steps", "Task", *(["X", "Y"] if sides else []), "X seeds", "Y seeds", name, "95% CI", prob,
            "Verdict", "Seeds needed", f"Paper: {name}", "Paper: seeds needed"]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows.itertuples():
        ci = f"[{r.ci_low:.{digits}f}, {r.ci_high:.{digits}f}]" if not pd.isna(r.ci_low) else \
            ("-" if r.verdict == "untested" else stats.no_interval_why(r.n_x, r.n_y))
        needed = f"{r.seeds_needed:.0f} ({r.gap_source})" if not pd.isna(r.seeds_needed) else "-"
        if r.task == AGGREGATE_TASK:
            x_seeds, y_seeds = _task_means(r.x_seeds, r.n_x), _task_means(r.y_seeds, r.n_y)
            x_seeds += f" (mean {r.x_mean:.0f})" if not pd.isna(r.x_mean) else ""
            y_seeds += f" (mean {r.y_mean:.0f})" if not pd.isna(r.y_mean) else ""
        else:
            x_seeds, y_seeds = _seeds(r.x_seeds, digits), _seeds(r.y_seeds, digits)
        paper_needed = _n(r.paper_seeds_needed) if r.paper_direction != "against" else "- (its means against)"
        pair = f"{r.x} | {r.y} | " if sides else ""
        md.append(f"| {budget_label(r.env_steps)} | {r.task} | {pair}{x_seeds} | {y_seeds} | "
                  f"{_n(r.statistic, digits)} | {ci} | {_n(r.prob, 2)} | {r.verdict} | {needed} | "
                  f"{verdict.paper_words(r)} | {paper_needed if r.paper_direction else '-'} |")
    return md


def render_md(claims: list[tuple[Claim, pd.DataFrame]], paper: pd.DataFrame, agreement: list[dict],
              coverage_text: str) -> str:
    md = ["# The paper's claims, and what this suite's runs say of them", "",
          "Generated by `python -m analysis.table` from the run records; do not edit by hand.", "",
          VERDICT_RULE, "", coverage_text + " ([figure](figures/coverage.png))", "", verdict.POWER_RULE, "",
          PAPER_RULE, "",
          "Returns are the evaluation return at exactly the budget, as in Table 1; the generalization claim reads "
          "each run's generalization score (`results/generalization.md`). Seeds are listed in seed order; where "
          "both sides are one agent on the same seeds, both are read on the seeds both have, like with like "
          "(`results/ablations.md` gives the base's full spread). `make compare X=<method> Y=<method>` writes the "
          "same row for any two methods with runs.", "",
          "## Summary", "",
          "Per claim and preset: the cells of the claim's scope (all tasks: 6 tasks at 2 budgets; the six-task "
          "mean: 2 budgets) by their verdicts.", "",
          "| Claim | X | Y | Scope | Cells | Verdict | The paper's Table 1 by the same rule |",
          "|---|---|---|---|---|---|---|"]
    for claim, rows in claims:
        for preset in claim.presets:
            count = preset_counts(claim, rows, preset)
            x_label, y_label = claim.sides(preset)
            md.append(f"| {claim.key}: {claim.short} | {x_label} | {y_label} | {claim.scope.replace('_', ' ')} | "
                      f"{verdict.counts_text(count, SCOPES[claim.scope])} | **{claim_verdict(claim, count)}** | "
                      f"{paper_summary(claim, paper)} |")
    md.append("")
    for claim, rows in claims:
        md += [f"## {claim.key}: {claim.short}", "", f"> {claim.words}", ">", f"> ({claim.where})", ""]
        if claim.differs_in:
            md += [f"X and Y differ in {claim.differs_in}.", ""]
        if claim.note:
            md += [claim.note, ""]
        for preset in claim.presets:
            count = preset_counts(claim, rows, preset)
            md.append(f"- **{claim.sides(preset)[0]}: {claim_verdict(claim, count)}**: "
                      f"{verdict.counts_text(count, SCOPES[claim.scope])} cells.")
        md += ["", paper_line(claim, paper), ""]
        if rows.empty:
            md += ["No finished run of either side: untested.", ""]
            continue
        md += evidence_table(rows, claim.relation, 2 if claim.scores == "generalization" else 0)
        if claim.scope == "every_task":
            untested = [f"{budget_label(b)} {t}" for b in BUDGETS for t in TASKS
                        if not ((rows["env_steps"] == b) & (rows["task"] == t)).any()]
            if untested:
                md += ["", f"No run of either side (untested): {', '.join(untested)}."]
        md.append("")
    md += ["## Our CCFDM beside the paper's number", "",
           f"Per cell: our mean with its 95% {stats.ONE_MEAN_METHOD} (an interval of one mean, shown from "
           f"{stats.ONE_MEAN_MIN_SEEDS} seeds, where its coverage was measured near nominal: `results/coverage.csv`), "
           "the paper's CCFDM mean ± sd (5 seeds), and whether our interval holds the paper's mean (agrees / "
           "differs); undecided below that.", ""]
    if not agreement:
        md += ["No finished run of " + " or ".join(FOCUS_AGENTS) + ".", ""]
    else:
        md += ["| Preset | Env steps | Task | Ours | 95% CI | Paper (CCFDM) | Ours - paper | Verdict |",
               "|---|---|---|---|---|---|---|---|"]
        for r in agreement:
            ci = f"[{r['ci_low']:.0f}, {r['ci_high']:.0f}]" if not pd.isna(r["ci_low"]) else \
                stats.no_interval_why(r["n"], minimum=stats.ONE_MEAN_MIN_SEEDS)
            md.append(f"| {r['preset']} | {budget_label(r['env_steps'])} | {r['task']} | "
                      f"{stats.seeds_text(r['seeds'])} (mean {r['mean']:.0f}) | {ci} | "
                      f"{_n(r['paper_mean'])} ± {_n(r['paper_sd'])} | {_n(r['difference'])} | {r['verdict']} |")
        md.append("")
    return "\n".join(md) + "\n"


def ledger(scores: pd.DataFrame, paper: pd.DataFrame, generalization: pd.DataFrame):
    """Each claim with its evidence rows, and the agreement rows."""
    claims = []
    for claim in CLAIMS:
        data = generalization if claim.scores == "generalization" else scores
        claims.append((claim, pd.DataFrame(evidence_rows(claim, data, paper), columns=COLUMNS)))
    return claims, agreement_rows(scores, paper)


def report(scores: pd.DataFrame, paper: pd.DataFrame, generalization_per_run: pd.DataFrame,
           coverage_record: pd.DataFrame, out: Path) -> list[Path]:
    """results/claims.md and claims.csv from our per-run scores, the paper's Table 1, the generalization runs and
    the coverage record (analysis.coverage)."""
    claims, agreement = ledger(scores, paper, per_run_scores(generalization_per_run))
    paths = [out / "claims.md", out / "claims.csv"]
    paths[0].write_text(render_md(claims, paper, agreement, coverage.summary_text(coverage_record)))
    verdicts = []
    for claim, rows in claims:
        by_preset = {p: claim_verdict(claim, preset_counts(claim, rows, p)) for p in claim.presets}
        verdicts.append(rows.assign(claim_verdict=rows["preset"].map(by_preset)))
    pd.concat(verdicts, ignore_index=True).to_csv(paths[1], index=False, float_format="%.4f")
    return paths

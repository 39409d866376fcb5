"""The claims ledger (part of `make table`): each claim the CCFDM paper makes, the suite's evidence from the
committed runs, and a verdict by one rule.

A claim compares CCFDM with another method (or with one of its own ablations) on the paper's tasks at 100k
and 500k env steps. CCFDM is each of this suite's presets of it that has runs (`ccfdm`: the paper's
Algorithm 1; `ccfdm_code`: the official code, which produced the paper's numbers); each evidence row names
its preset. Against an ablation of the preset, both sides are read on the seeds both have (like with like).
Per task and budget where a side has finished runs, a row gives each side's seeds, the
difference of means X - Y (analysis.stats.DIFFERENCE_SIGN), and, under the pages' interval rule
(analysis.stats.MIN_SEEDS seeds per side), its 95% interval (Welch's t; against an ablation, on the same seeds, the
paired t-interval of the per-seed differences; coverage measured by analysis.coverage) and P(X > Y).

The verdict of one row, by the rule stated at the top of the page:
    untested      a side has no finished run
    undecided     a side has fewer than MIN_SEEDS seeds, or the interval of X - Y holds the claim's threshold
    supported     the interval lies above the threshold
    contradicted  the interval lies below it
The threshold is 0 for "X beats Y" and -MATCH_MARGIN for "X matches / nearly reaches Y". A claim "on every
task" is supported when each of the paper's tasks is, contradicted when any task is; another claim is
supported (contradicted) when some row is and none says the opposite; else undecided.

Seeds per side that would decide a row: n = (z_{1-alpha/2} + z_{1-beta})^2 (s_x^2 + s_y^2) / delta^2, a plain
two-sample normal power estimate at alpha = 0.05 (two-sided), power 0.8, with s_x, s_y the observed seed sds
(for a side with one seed: the paper's sd, else the other side's) and delta the gap to detect: the paper's own
gap over the threshold where the paper gives both numbers, else the observed one; never below MIN_SEEDS, the
fewest the rule decides on.

Writes results/claims.md and results/claims.csv.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from analysis import BUDGETS, FOCUS_AGENTS, TASKS, coverage, stats
from analysis.collect import paper_cell
from ccfdm.harness.benchmark import budget_label

MATCH_MARGIN = 100.0  # return points (a tenth of DMC's 0..1000) by which "matches" / "nearly reaches" may fall short
ALPHA, POWER = 0.05, 0.8

COLUMNS = ["claim", "preset", "env_steps", "task", "x", "y", "n_x", "n_y", "x_seeds", "y_seeds", "x_mean",
           "y_mean", "difference", "ci_low", "ci_high", "prob_improvement", "threshold", "verdict",
           "seeds_needed", "gap_source"]


@dataclass(frozen=True)
class Claim:
    key: str
    words: str  # the paper's words
    where: str  # where the paper says it (ccfdm-paper.tex)
    versus: str  # the other side: a method label of this suite, or "+<ablation>" of the preset itself
    paper_versus: str | None  # the other side's column in the paper's Table 1 (None: the paper gives no number)
    relation: str  # "beats" (threshold 0) or "matches" (threshold -MATCH_MARGIN)
    every_task: bool  # the claim is made of each of the paper's tasks
    scores: str = "return"  # "return" (evaluation at the budget) or "generalization" (mean ratio to clean)
    presets: tuple[str, ...] = FOCUS_AGENTS  # the presets the claim is tested on

    @property
    def is_ablation(self) -> bool:
        """Against an ablation of the preset itself: the two sides are read on the seeds both have."""
        return self.versus.startswith("+")


CLAIMS = (
    Claim("beats_curl", "CCFDM significantly improved performance over the baselines: SAC-CURL, PlaNet, SAC-AE, "
          "SAC-Pixel in all tasks", "Sec. V-B (Experiment result); Table 1", "curl", "SAC-CURL", "beats", True),
    Claim("beats_sac_pixel", "CCFDM significantly improved performance over the baselines: ... SAC-Pixel in all "
          "tasks", "Sec. V-B (Experiment result); Table 1", "sac_pixel", "SAC-Pixel", "beats", True),
    Claim("nearly_sac_state", "CCFDM nearly reaches the performance of learning from the state indicated by "
          "performance of the SAC State", "Sec. V-B (Experiment result); Fig. 3", "sac_state", "SAC-State",
          "matches", True),
    Claim("matches_drq", "CCFDM achieves state-of-the-art performance on four out of six tasks and just below DrQ "
          "on the Finger-Spin and the Cheetah-Run; CCFDM matches state-of-the-art performance of DrQ",
          "Sec. V-B; Table 1 caption; Fig. 4 caption", "drq", "DrQ", "matches", True),
    Claim("curiosity_helps", "introduce simple but effective curiosity module which can utilize existing FDM to "
          "achieve better exploration", "Sec. I, contribution (ii)", "+no_curiosity", None, "beats", False),
    Claim("fdm_helps", "incorporating a forward dynamics model into contrastive learning framework helps IE "
          "capture both spatial and temporal information in order to improve IE learning",
          "Sec. VI (Conclusion); Sec. I, contribution (i)", "+no_fdm", None, "beats", False),
    # The paper preset trains at batch 512 and its batch_size_128 ablation at 128; the official code's preset
    # trains at 128 already, so only the paper preset tests this claim.
    Claim("larger_batch_helps", "the larger batch size gives better performance", "Sec. V-C (Discussion)",
          "+batch_size_128", None, "beats", False, presets=("ccfdm",)),
    Claim("generalizes_better", "CCFDM improves feature representation learning in terms of data-efficiency and "
          "generalization ... compared to recent state-of-the-art methods (the paper reports no generalization "
          "measurement)", "Abstract; Sec. I; Sec. VI", "curl", None, "beats", False, scores="generalization"),
)

VERDICT_RULE = (
    f"The rule: a row compares CCFDM (X, each preset with runs) with the claim's other side (Y) on one task and "
    f"budget. It is **untested** where a side has no finished run; **undecided** where a side has fewer than "
    f"{stats.MIN_SEEDS} seeds (the pages' interval rule: the fewest seeds at which the interval's coverage was "
    f"measured near nominal) or where the 95% interval of the difference of means X - Y holds the claim's "
    f"threshold: {stats.DIFFERENCE_METHOD} for independent seeds, the {stats.PAIRED_METHOD} of the per-seed "
    f"differences against an ablation on the same seeds. {stats.DIFFERENCE_SIGN}. "
    f"**supported** where that interval lies above the threshold, **contradicted** where it lies below. The "
    f"threshold is 0 for 'beats' and -{MATCH_MARGIN:.0f} (a tenth of DMC's return range) for 'matches' and "
    f"'nearly reaches'. A claim made of every task is supported when each of the paper's six tasks is, "
    f"contradicted when any is; another claim is supported (contradicted) when a row is and none says the "
    f"opposite, else undecided.")
POWER_RULE = (
    "Seeds per side that would decide a row: n = (z_0.975 + z_0.8)^2 (s_x^2 + s_y^2) / delta^2 (a two-sample normal "
    "power estimate: alpha 0.05 two-sided, power 0.8), s_x and s_y the observed seed sds over all of each side's "
    "seeds (for a side with one seed: the paper's sd, else the other side's), delta the gap to detect: the paper's "
    "own gap over the threshold where the paper has both "
    f"numbers ('paper gap'), else the observed difference ('observed gap'); never below the rule's {stats.MIN_SEEDS}.")


def seeds_needed(sd_x: float, sd_y: float, delta: float) -> float:
    """Two-sample normal power estimate of the seeds per side that detect a gap `delta` (module docstring)."""
    if not (delta > 0) or pd.isna(sd_x) or pd.isna(sd_y):
        return np.nan
    z = scipy_stats.norm.ppf(1 - ALPHA / 2) + scipy_stats.norm.ppf(POWER)
    return float(max(stats.MIN_SEEDS, math.ceil(z ** 2 * (sd_x ** 2 + sd_y ** 2) / delta ** 2)))


def row_verdict(x: np.ndarray, y: np.ndarray, threshold: float,
                paired: bool = False) -> tuple[str, float, float, float]:
    """(verdict, ci_low, ci_high, P(X > Y)) of one task and budget, by the page's rule; `paired`: x[i] and y[i]
    ran the same seed."""
    if not len(x) or not len(y):
        return "untested", np.nan, np.nan, np.nan
    if not stats.supports_interval(len(x), len(y)):
        return "undecided", np.nan, np.nan, np.nan
    low, high = stats.difference_interval(x, y, paired=paired)
    prob = stats.probability_of_improvement([x], [y])
    verdict = "supported" if low > threshold else "contradicted" if high < threshold else "undecided"
    return verdict, low, high, prob


def claim_verdict(claim: Claim, rows: pd.DataFrame) -> str:
    tested = rows[rows["verdict"] != "untested"]
    if tested.empty:
        return "untested"
    said = set(tested["verdict"])
    if claim.every_task:
        if "contradicted" in said:
            return "contradicted"
        per_task = tested.groupby(["env_steps", "task"])["verdict"].apply(set)
        complete = all((b, t) in per_task.index and "supported" in per_task[(b, t)] for b in BUDGETS for t in TASKS)
        return "supported" if complete else "undecided"
    if "supported" in said and "contradicted" not in said:
        return "supported"
    if "contradicted" in said and "supported" not in said:
        return "contradicted"
    return "undecided"


def generalization_scores(per_run: pd.DataFrame) -> pd.DataFrame:
    """Per run (task, method, seed): the mean over perturbed settings of its return there / its clean return."""
    rows = []
    for (task, method, seed), g in per_run.groupby(["task", "method", "seed"], sort=True):
        clean = g.loc[g["setting"] == "clean", "mean_return"]
        perturbed = g.loc[g["setting"] != "clean", "mean_return"]
        if len(clean) and clean.iloc[0] and len(perturbed):
            rows.append({"task": task, "method": method, "seed": seed, "env_steps": int(g["checkpoint_env_step"].max()),
                         "score": float(perturbed.mean() / clean.iloc[0])})
    return pd.DataFrame(rows, columns=["task", "method", "seed", "env_steps", "score"])


def _side(scores: pd.DataFrame, label: str, task: str, budget: int) -> pd.Series:
    sel = scores[(scores["method"] == label) & (scores["task"] == task) & (scores["env_steps"] == budget)]
    return sel.set_index("seed")["score"].sort_index()


def _sd(side: pd.Series, fallback: float) -> float:
    """The seeds' sample sd; `fallback` for fewer than two seeds."""
    return float(side.std(ddof=1)) if len(side) > 1 else fallback


def evidence_rows(claim: Claim, scores: pd.DataFrame, paper: pd.DataFrame) -> list[dict]:
    """One row per preset with runs, budget and task where at least one side has a run (the rest: untested)."""
    rows = []
    threshold = 0.0 if claim.relation == "beats" else -MATCH_MARGIN
    for preset in claim.presets:
        # X is the preset itself: against an ablation of it, the side the claim says should win.
        x_label = preset
        y_label = preset + claim.versus if claim.is_ablation else claim.versus
        # a preset with no run has no row, but against its own ablation the ablation's runs show what is left
        if not (scores["method"].isin([x_label, y_label] if claim.is_ablation else [x_label])).any():
            continue
        for budget in BUDGETS:
            for task in TASKS:
                x, y = _side(scores, x_label, task, budget), _side(scores, y_label, task, budget)
                if x.empty and y.empty:
                    continue
                paper_x = paper_cell(paper, "CCFDM", task, budget) if claim.scores == "return" else (np.nan, np.nan)
                paper_y = paper_cell(paper, claim.paper_versus, task, budget)
                # all of each side's seeds (before an ablation's like-with-like selection), else the paper's sd
                sd_x, sd_y = _sd(x, paper_x[1]), _sd(y, paper_y[1])
                if claim.is_ablation and len(x) and len(y):
                    common = x.index.intersection(y.index)
                    x, y = x.loc[common], y.loc[common]
                verdict, low, high, prob = row_verdict(x.to_numpy(float), y.to_numpy(float), threshold,
                                                       paired=claim.is_ablation)
                difference = x.mean() - y.mean() if len(x) and len(y) else np.nan
                if not pd.isna(paper_x[0]) and not pd.isna(paper_y[0]):
                    delta, source = paper_x[0] - paper_y[0] - threshold, "paper gap"
                else:
                    delta, source = abs(difference - threshold), "observed gap"
                sd_x, sd_y = (sd_y if pd.isna(sd_x) else sd_x), (sd_x if pd.isna(sd_y) else sd_y)  # else the other's
                needed = seeds_needed(sd_x, sd_y, delta) if len(x) and len(y) else np.nan
                rows.append({"claim": claim.key, "preset": preset, "env_steps": budget, "task": task, "x": x_label,
                             "y": y_label, "n_x": len(x), "n_y": len(y),
                             "x_seeds": ";".join(f"{v:.4g}" for v in x), "y_seeds": ";".join(f"{v:.4g}" for v in y),
                             "x_mean": x.mean() if len(x) else np.nan, "y_mean": y.mean() if len(y) else np.nan,
                             "difference": difference, "ci_low": low, "ci_high": high, "prob_improvement": prob,
                             "threshold": threshold, "verdict": verdict, "seeds_needed": needed,
                             "gap_source": source if not pd.isna(needed) else ""})
    return rows


def agreement_rows(scores: pd.DataFrame, paper: pd.DataFrame) -> list[dict]:
    """Each preset's cells beside the paper's CCFDM number: agrees where its mean's 95% bootstrap interval (under
    the interval rule) holds the paper's mean, differs where it does not, undecided below the rule."""
    rows = []
    for preset in FOCUS_AGENTS:
        for budget in BUDGETS:
            for task in TASKS:
                ours = _side(scores, preset, task, budget)
                paper_mean, paper_sd = paper_cell(paper, "CCFDM", task, budget)
                if ours.empty:
                    continue
                low = high = np.nan
                verdict = "undecided"
                if stats.supports_interval(len(ours)):
                    low, high = stats.mean_ci_over_seeds(ours.to_numpy(float))
                    verdict = "agrees" if low <= paper_mean <= high else "differs"
                rows.append({"preset": preset, "env_steps": budget, "task": task, "n": len(ours),
                             "seeds": ours.to_numpy(float), "mean": ours.mean(), "ci_low": low, "ci_high": high,
                             "paper_mean": paper_mean, "paper_sd": paper_sd,
                             "difference": ours.mean() - paper_mean, "verdict": verdict})
    return rows


def _n(x: float, digits: int = 0) -> str:
    return "-" if pd.isna(x) else f"{x:.{digits}f}"


def _seeds(text: str, digits: int) -> str:
    """A row's recorded seeds (';'-joined) as the pages show them, e.g. 'n = 3: 733, 427, 736'."""
    return stats.seeds_text([float(v) for v in text.split(";")], digits) if text else "no run"


def tested_cells(rows: pd.DataFrame) -> int:
    """The task x budget cells of a claim where some row (any preset) is tested."""
    tested = rows[rows["verdict"] != "untested"]
    return len(set(zip(tested["env_steps"], tested["task"])))


def render_md(claims: list[tuple[Claim, str, pd.DataFrame]], agreement: list[dict], coverage_text: str) -> str:
    md = ["# The paper's claims, and what this suite's runs say of them", "",
          "Generated by `python -m analysis.table` from the run records; do not edit by hand.", "",
          VERDICT_RULE, "", coverage_text + " ([figure](figures/coverage.png))", "", POWER_RULE, "",
          "Returns are the evaluation return at exactly the budget, as in Table 1; the generalization claim reads "
          "each run's mean ratio of its return under the visual perturbations of `make generalize` to its clean "
          "return (`results/generalization.md`). Seeds are listed in seed order; against an ablation of the preset, "
          "both sides are read on the seeds both have, like with like (`results/ablations.md` gives the base's "
          "full spread).", "",
          "## Summary", "", f"'Cells tested': the claim's task x budget cells ({len(TASKS)} tasks at "
          f"{len(BUDGETS)} budgets) where both sides have a finished run.", "",
          "| Claim | Where | Versus | Verdict | Cells tested / all |", "|---|---|---|---|---|"]
    for claim, verdict, rows in claims:
        versus = f"CCFDM{claim.versus}" if claim.versus.startswith("+") else claim.versus
        md.append(f"| {claim.words} | {claim.where} | {versus} | **{verdict}** | {tested_cells(rows)} / "
                  f"{len(TASKS) * len(BUDGETS)} |")
    md.append("")
    for claim, verdict, rows in claims:
        md += [f"## {claim.key}: {verdict}", "", f"> {claim.words}", ">", f"> ({claim.where})", ""]
        if rows.empty:
            md += ["No finished run of either side: untested.", ""]
            continue
        digits = 2 if claim.scores == "generalization" else 0
        md += ["| Env steps | Task | X | Y | X seeds | Y seeds | X - Y | 95% CI | P(X > Y) | Verdict | Seeds needed |",
               "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows.itertuples():
            ci = f"[{r.ci_low:.{digits}f}, {r.ci_high:.{digits}f}]" if not pd.isna(r.ci_low) else \
                ("-" if r.verdict == "untested" else stats.no_interval_why(r.n_x, r.n_y))
            needed = f"{r.seeds_needed:.0f} ({r.gap_source})" if not pd.isna(r.seeds_needed) else "-"
            md.append(f"| {budget_label(r.env_steps)} | {r.task} | {r.x} | {r.y} | {_seeds(r.x_seeds, digits)} | "
                      f"{_seeds(r.y_seeds, digits)} | {_n(r.difference, digits)} | {ci} | {_n(r.prob_improvement, 2)} "
                      f"| {r.verdict} | {needed} |")
        untested = [f"{budget_label(b)} {t}" for b in BUDGETS for t in TASKS
                    if not ((rows["env_steps"] == b) & (rows["task"] == t)).any()]
        if claim.every_task and untested:
            md += ["", f"No run of either side (untested): {', '.join(untested)}."]
        md.append("")
    md += ["## Our CCFDM beside the paper's number", "",
           f"Per cell: our mean with its 95% percentile bootstrap interval under the rule (at least {stats.MIN_SEEDS} "
           "seeds; an interval of one mean, whose coverage is not measured here), the "
           "paper's CCFDM mean ± sd (5 seeds), and whether our interval holds the paper's mean (agrees / differs); "
           "undecided below the rule.", ""]
    if not agreement:
        md += ["No finished run of " + " or ".join(FOCUS_AGENTS) + ".", ""]
    else:
        md += ["| Preset | Env steps | Task | Ours | 95% CI | Paper (CCFDM) | Ours - paper | Verdict |",
               "|---|---|---|---|---|---|---|---|"]
        for r in agreement:
            ci = f"[{r['ci_low']:.0f}, {r['ci_high']:.0f}]" if not pd.isna(r["ci_low"]) else \
                stats.no_interval_why(r["n"])
            md.append(f"| {r['preset']} | {budget_label(r['env_steps'])} | {r['task']} | "
                      f"{stats.seeds_text(r['seeds'])} (mean {r['mean']:.0f}) | {ci} | "
                      f"{_n(r['paper_mean'])} ± {_n(r['paper_sd'])} | {_n(r['difference'])} | {r['verdict']} |")
        md.append("")
    return "\n".join(md) + "\n"


def ledger(scores: pd.DataFrame, paper: pd.DataFrame, generalization: pd.DataFrame):
    """Each claim with its verdict and evidence rows, and the agreement rows."""
    claims = []
    for claim in CLAIMS:
        data = generalization if claim.scores == "generalization" else scores
        rows = pd.DataFrame(evidence_rows(claim, data, paper), columns=COLUMNS)
        claims.append((claim, claim_verdict(claim, rows), rows))
    return claims, agreement_rows(scores, paper)


def report(scores: pd.DataFrame, paper: pd.DataFrame, generalization_per_run: pd.DataFrame,
           coverage_record: pd.DataFrame, out: Path) -> list[Path]:
    """results/claims.md and claims.csv from our per-run scores, the paper's Table 1, the generalization runs and
    the coverage record (analysis.coverage)."""
    claims, agreement = ledger(scores, paper, generalization_scores(generalization_per_run))
    paths = [out / "claims.md", out / "claims.csv"]
    paths[0].write_text(render_md(claims, agreement, coverage.summary_text(coverage_record)))
    table = pd.concat([rows.assign(claim_verdict=verdict) for _, verdict, rows in claims], ignore_index=True)
    table.to_csv(paths[1], index=False, float_format="%.4f")
    return paths

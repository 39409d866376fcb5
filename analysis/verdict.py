"""The pages' rule for one comparison of X with Y: the claims ledger's rows and `make compare` read it alone.

A comparison is made on one task and budget (a cell), or on the mean over the paper's six tasks (an aggregate,
as the paper's Fig. 3). Its statistic is D = mean(X) - c mean(Y), positive where the claim holds:

    beats     c = 1                X scores higher than Y
    matches   c = MATCH_FRACTION   X reaches at least that share of Y's score: a threshold relative to the task's
                                   own scale (Y's score there), the same on a task scored near 1000 and on one
                                   scored near 300

Verdict of a comparison (analysis.stats holds the interval rule):
    untested      a side has no finished run (an aggregate: on some task)
    undecided     a side has fewer than stats.MIN_SEEDS seeds, or the 95% interval of D holds 0
    supported     the interval lies above 0
    contradicted  the interval lies below 0
The interval is Welch's t-interval of mean(X) - mean(cY) over independent seeds; the paired t-interval of the
per-seed x_i - c y_i where both sides are one agent on the same seeds (an ablation against its base, or two
ablations of one preset); for an aggregate, the Welch-Satterthwaite interval of the difference of the means of
task means (stats.aggregate_interval). The coverage of each is measured (analysis.coverage).

Seeds per side that would decide it: n = (z_0.975 + z_0.8)^2 V / delta^2 (a two-sample normal power estimate,
alpha 0.05 two-sided, power 0.8), V = s_x^2 + c^2 s_y^2 for a cell and the mean over tasks of that, divided by
the number of tasks, for an aggregate; never below stats.MIN_SEEDS, the fewest the rule decides on.

The paper's own numbers (Table 1: mean and sd of PAPER_SEEDS seeds per cell) are held to the same rule.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats as scipy_stats

from analysis import stats

MATCH_FRACTION = 0.9  # "X matches / nearly reaches Y": X's mean is at least 90% of Y's
RELATIONS = {"beats": 1.0, "matches": MATCH_FRACTION}  # relation -> c of D = mean(X) - c mean(Y)
PAPER_SEEDS = 5  # the paper's Table 1: five seeds per cell (Sec. V-B)
ALPHA, POWER = 0.05, 0.8

RELATION_RULE = (
    f"X - Y for 'beats' (X scores higher than Y), X - {MATCH_FRACTION:g} Y for 'matches' and 'nearly reaches' (X "
    f"reaches at least {100 * MATCH_FRACTION:.0f}% of Y's score: a threshold relative to the task's own scale, Y's "
    f"score there)")
POWER_RULE = (
    "Seeds per side that would decide a comparison: n = (z_0.975 + z_0.8)^2 V / delta^2 (a two-sample normal power "
    "estimate: alpha 0.05 two-sided, power 0.8), V = s_x^2 + c^2 s_y^2 (c: 1 for 'beats', "
    f"{MATCH_FRACTION:g} for 'matches') with s_x and s_y the seed sds over all of each side's seeds (for a side with "
    "one seed: the paper's sd, else the other side's), for the six-task mean the mean of the tasks' V divided by "
    "six; delta the gap to detect: the paper's own statistic where the paper has both numbers ('paper gap'), else "
    f"the observed one ('observed gap'); never below the rule's {stats.MIN_SEEDS}.")


def statistic_name(relation: str) -> str:
    """The statistic's name as the pages print it: 'X - Y' or 'X - 0.9 Y'."""
    factor = RELATIONS[relation]
    return "X - Y" if factor == 1.0 else f"X - {factor:g} Y"


def seeds_needed(variance: float, delta: float) -> float:
    """The two-sample normal power estimate n = (z_{1-alpha/2} + z_{1-beta})^2 V / delta^2 of the seeds per side
    that detect a gap `delta` (module docstring); NaN where there is no gap to detect or no spread known."""
    if not (delta > 0) or pd.isna(variance):
        return np.nan
    z = scipy_stats.norm.ppf(1 - ALPHA / 2) + scipy_stats.norm.ppf(POWER)
    return float(max(stats.MIN_SEEDS, math.ceil(z ** 2 * variance / delta ** 2)))


def decide(low: float, high: float) -> str:
    """The verdict of an interval of D: above 0 supports the claim, below 0 contradicts it, else undecided."""
    return "supported" if low > 0 else "contradicted" if high < 0 else "undecided"


def cell(x: np.ndarray, y: np.ndarray, relation: str, paired: bool = False) -> dict:
    """One task and budget: the verdict, D, its interval and P(X > cY) under the rule; `paired`: x[i] and y[i]
    ran the same seed of one agent."""
    c = RELATIONS[relation]
    x, y = np.asarray(x, float), c * np.asarray(y, float)
    out = {"verdict": "untested", "statistic": np.nan, "ci_low": np.nan, "ci_high": np.nan, "prob": np.nan}
    if not len(x) or not len(y):
        return out
    out.update(verdict="undecided", statistic=float(x.mean() - y.mean()))
    if stats.supports_interval(len(x), len(y)):
        low, high = stats.difference_interval(x, y, paired=paired)
        out.update(verdict=decide(low, high), ci_low=low, ci_high=high,
                   prob=stats.probability_of_improvement([x], [y]))
    return out


def aggregate(x_per_task: list[np.ndarray], y_per_task: list[np.ndarray], relation: str) -> dict:
    """The mean over tasks of each side's task means: untested unless every task has both sides' runs."""
    c = RELATIONS[relation]
    out = {"verdict": "untested", "statistic": np.nan, "ci_low": np.nan, "ci_high": np.nan, "prob": np.nan}
    if not x_per_task or any(not len(s) for s in list(x_per_task) + list(y_per_task)):
        return out
    out.update(verdict="undecided", statistic=stats.mean_of_task_means(x_per_task)
               - c * stats.mean_of_task_means(y_per_task))
    if stats.supports_interval(*(len(s) for s in list(x_per_task) + list(y_per_task))):
        low, high = stats.aggregate_interval(x_per_task, y_per_task, factor=c)
        out.update(verdict=decide(low, high), ci_low=low, ci_high=high,
                   prob=stats.probability_of_improvement(x_per_task, [c * np.asarray(y, float) for y in y_per_task]))
    return out


def paper_comparison(x: list[tuple[float, float]], y: list[tuple[float, float]], relation: str) -> dict:
    """The paper's own numbers under the same rule: per task its (mean, sd) of PAPER_SEEDS seeds on each side
    (one task: a cell; several: their mean). The statistic, the verdict, whether its means point for or against
    the claim, and the seeds per side its own gap and spread would need; empty where a number is missing."""
    c = RELATIONS[relation]
    if not x or any(pd.isna(v) for pair in list(x) + list(y) for v in pair):
        return {"paper_statistic": np.nan, "paper_verdict": "", "paper_direction": "", "paper_seeds_needed": np.nan}
    tasks = len(x)
    statistic = float(np.mean([m for m, _ in x]) - c * np.mean([m for m, _ in y]))
    verdict = "undecided"
    if stats.supports_interval(PAPER_SEEDS, PAPER_SEEDS):
        low, high = stats.aggregate_interval_from_summary(x, y, PAPER_SEEDS, factor=c)
        verdict = decide(low, high)
    variance = float(np.mean([sx ** 2 + c ** 2 * sy ** 2 for (_, sx), (_, sy) in zip(x, y)])) / tasks
    return {"paper_statistic": statistic, "paper_verdict": verdict,
            "paper_direction": "for" if statistic > 0 else "against",
            "paper_seeds_needed": seeds_needed(variance, statistic)}


def paper_words(row) -> str:
    """A row's paper cell as the pages print it, e.g. '-33: undecided (5 v 5 < 7 seeds), its means against'."""
    if pd.isna(row.paper_statistic):
        return "-"
    why = f" (n = {PAPER_SEEDS} vs {PAPER_SEEDS} < {stats.MIN_SEEDS} seeds)" \
        if not stats.supports_interval(PAPER_SEEDS, PAPER_SEEDS) else ""
    return f"{row.paper_statistic:.0f}: {row.paper_verdict}{why}, its means {row.paper_direction} the claim"


def counts(verdicts, cells: int) -> dict[str, int]:
    """How many of a scope's `cells` are supported, contradicted, undecided; the rest untested."""
    said = list(verdicts)
    out = {v: said.count(v) for v in ("supported", "contradicted", "undecided")}
    out["untested"] = cells - sum(out.values())
    return out


def counts_text(count: dict[str, int], cells: int) -> str:
    return (f"supported on {count['supported']}, contradicted on {count['contradicted']}, undecided on "
            f"{count['undecided']}, untested on {count['untested']} of {cells}")

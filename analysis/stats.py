"""Aggregate statistics for few-run deep RL evaluation.

Reference: R. Agarwal, M. Schwarzer, P. S. Castro, A. Courville, M. G. Bellemare, "Deep
Reinforcement Learning at the Edge of the Statistical Precipice", NeurIPS 2021.

Implemented with scipy only (rliable does not work with pandas 3). Scores passed here are
already normalised (DMC return / 1000). Input per method: a list of 1-D arrays, one per task,
each holding that task's per-run scores.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
N_RESAMPLES = 10_000
SEED = 0  # fixed, so regenerated tables are identical

# The pages' one rule for intervals: an interval, a probability of improvement or a verdict is shown only where
# every side has at least this many seeds on every task it covers. An interval of a difference of means is
# Welch's t-interval (independent seeds) or the paired t-interval of per-seed differences (the same seeds on both
# sides). The minimum is where their coverage was measured within COVERAGE_TOLERANCE of CONFIDENCE on normal and
# on bimodal (cartpole-like) seeds (analysis.coverage, results/coverage.csv): at 5 v 5 bimodal seeds Welch's
# interval covers about 98%, and the percentile bootstrap the pages used before covers below 90% at 5 v 5.
MIN_SEEDS = 7
COVERAGE_TOLERANCE = 0.02
# An interval of one mean over seeds (our cell beside the paper's number, a curve's band) is the one-sample
# t-interval, shown from this many seeds: the fewest from which its coverage was measured within
# COVERAGE_TOLERANCE of CONFIDENCE on bimodal seeds too (at 7 it covers about 91% there: one mean of a skewed
# sample is harder than a difference of two).
ONE_MEAN_MIN_SEEDS = 8
ONE_MEAN_METHOD = "one-sample t-interval"
DIFFERENCE_METHOD = "Welch's t-interval"
PAIRED_METHOD = "paired t-interval"
AGGREGATE_METHOD = "Welch-Satterthwaite t-interval"  # of a difference of means of task means
# The one sign of a difference on every page.
DIFFERENCE_SIGN = ("X - Y is the side under study minus the side it is compared with: a CCFDM preset minus the "
                   "other method, a base minus its ablation (positive where the base scores higher)")


def supports_mean_interval(seed_count: int) -> bool:
    """The pages' rule for an interval of one mean: at least ONE_MEAN_MIN_SEEDS seeds."""
    return seed_count >= ONE_MEAN_MIN_SEEDS


def mean_interval(values, confidence: float = CONFIDENCE):
    """The one-sample t-interval of the mean over seeds, along the last axis (vectorised)."""
    x = np.asarray(values, float)
    n = x.shape[-1]
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * x.std(axis=-1, ddof=1) / np.sqrt(n)
    return x.mean(axis=-1) - half, x.mean(axis=-1) + half


def supports_interval(*seed_counts: int) -> bool:
    """The pages' rule: every side (each count: one method's seeds on one task) has at least MIN_SEEDS seeds."""
    return bool(seed_counts) and min(seed_counts) >= MIN_SEEDS


def welch_interval(x, y, confidence: float = CONFIDENCE):
    """Welch's t-interval of mean(x) - mean(y) for independent samples, along the last axis (vectorised)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    nx, ny = x.shape[-1], y.shape[-1]
    vx, vy = x.var(axis=-1, ddof=1) / nx, y.var(axis=-1, ddof=1) / ny
    se2 = vx + vy
    with np.errstate(invalid="ignore", divide="ignore"):  # equal seeds on both sides: a zero-width interval
        df = se2 ** 2 / (vx ** 2 / (nx - 1) + vy ** 2 / (ny - 1))
    half = stats.t.ppf(0.5 + confidence / 2, np.where(se2 > 0, df, 1.0)) * np.sqrt(se2)
    diff = x.mean(axis=-1) - y.mean(axis=-1)
    return diff - half, diff + half


def paired_interval(x, y, confidence: float = CONFIDENCE):
    """Paired t-interval of the mean per-seed difference x - y (x[i], y[i]: one seed), along the last axis."""
    d = np.asarray(x, float) - np.asarray(y, float)
    n = d.shape[-1]
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * d.std(axis=-1, ddof=1) / np.sqrt(n)
    return d.mean(axis=-1) - half, d.mean(axis=-1) + half


def _satterthwaite_interval(difference, variances, dofs, confidence: float):
    """difference -/+ t_{df} sqrt(sum variances), df by Satterthwaite's approximation from each independent
    term's variance and degrees of freedom; a zero-width interval where every term is 0."""
    se2 = sum(variances)
    with np.errstate(invalid="ignore", divide="ignore"):
        df = se2 ** 2 / sum(v ** 2 / d for v, d in zip(variances, dofs))
    half = stats.t.ppf(0.5 + confidence / 2, np.where(se2 > 0, df, 1.0)) * np.sqrt(se2)
    return difference - half, difference + half


def aggregate_interval(x_per_task, y_per_task, factor: float = 1.0, confidence: float = CONFIDENCE):
    """The Welch-Satterthwaite t-interval of mean_t mean(x_t) - factor mean_t mean(y_t), the difference of two
    means of task means (T tasks, every task and side independent): its variance is
    sum_t (s_xt^2 / n_xt + factor^2 s_yt^2 / n_yt) / T^2, its degrees of freedom Satterthwaite's. One task and
    factor 1 is Welch's interval. Vectorised along the last axis of each task's array."""
    tasks = len(x_per_task)
    sides = [(np.asarray(s, float), 1.0) for s in x_per_task] + [(np.asarray(s, float), factor) for s in y_per_task]
    variances = [c ** 2 * s.var(axis=-1, ddof=1) / s.shape[-1] / tasks ** 2 for s, c in sides]
    difference = np.mean([np.asarray(s, float).mean(axis=-1) for s in x_per_task], axis=0) \
        - factor * np.mean([np.asarray(s, float).mean(axis=-1) for s in y_per_task], axis=0)
    return _satterthwaite_interval(difference, variances, [s.shape[-1] - 1 for s, _ in sides], confidence)


def aggregate_interval_from_summary(x, y, n: int, factor: float = 1.0,
                                    confidence: float = CONFIDENCE) -> tuple[float, float]:
    """aggregate_interval from each task's published (mean, sd) of `n` seeds per side (a paper's table)."""
    tasks = len(x)
    terms = [(sd, 1.0) for _, sd in x] + [(sd, factor) for _, sd in y]
    variances = [c ** 2 * sd ** 2 / n / tasks ** 2 for sd, c in terms]
    difference = np.mean([m for m, _ in x]) - factor * np.mean([m for m, _ in y])
    low, high = _satterthwaite_interval(difference, variances, [n - 1] * len(terms), confidence)
    return float(low), float(high)


def difference_interval(x, y, paired: bool = False) -> tuple[float, float]:
    """The pages' 95% interval of mean(x) - mean(y): paired on the same seeds, else Welch's."""
    low, high = (paired_interval if paired else welch_interval)(x, y)
    return float(low), float(high)


def no_interval_why(*seed_counts: int, what: str = "interval", minimum: int = MIN_SEEDS) -> str:
    """Why a page gives no interval (or no `what`), e.g. 'n = 3 vs 2 < 7 seeds: no interval'."""
    shown = " vs ".join(str(n) for n in seed_counts)
    return f"n = {shown} < {minimum} seeds: no {what}"


def scores_text(scores, digits: int = 0) -> str:
    """Scores in their order, e.g. '427, 733, 736'."""
    return ", ".join(f"{float(v):.{digits}f}" for v in scores)


def seeds_text(scores, digits: int = 0) -> str:
    """The seeds' own scores, in seed order, e.g. 'n = 3: 427, 733, 736'."""
    return f"n = {len(scores)}: {scores_text(scores, digits)}"


def iqm(scores) -> float:
    """Interquartile mean: mean of the middle 50% of all runs pooled across tasks.

    Agarwal et al. 2021, Sec. 4.3: trims 25% at each end (scipy.stats.trim_mean), robust to
    outlier runs yet less noisy than the median.
    """
    x = np.concatenate([np.asarray(s, float).ravel() for s in scores]) if isinstance(scores, list) \
        else np.asarray(scores, float).ravel()
    return float(stats.trim_mean(x, 0.25)) if x.size else float("nan")


def mean_of_task_means(scores_per_task) -> float:
    """Mean over tasks of each task's mean run score (the 'mean' aggregate, Agarwal et al. 2021)."""
    return float(np.mean([np.mean(s) for s in scores_per_task])) if len(scores_per_task) else float("nan")


def _iqm_stat(*samples, axis=-1):
    return stats.trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)


def _mean_stat(*samples, axis=-1):
    return np.mean([np.mean(s, axis=axis) for s in samples], axis=0)


def stratified_bootstrap_ci(scores_per_task, statistic: str = "iqm", confidence: float = CONFIDENCE,
                            n_resamples: int = N_RESAMPLES, seed: int = SEED) -> tuple[float, float]:
    """Percentile stratified-bootstrap CI of an aggregate (Agarwal et al. 2021, Sec. 4.2).

    Runs are resampled with replacement within each task (one scipy sample per task,
    paired=False), then the aggregate is recomputed on the pooled resample. Every task needs at
    least 2 runs: a single-run task cannot be resampled and would fake certainty, so the
    interval is (nan, nan) then. The pages show an interval only under the stricter MIN_SEEDS rule.
    """
    samples = [np.asarray(s, float).ravel() for s in scores_per_task]
    if not samples or min(len(s) for s in samples) < 2:
        return float("nan"), float("nan")
    fn = {"iqm": _iqm_stat, "mean": _mean_stat}[statistic]
    res = stats.bootstrap(samples, fn, paired=False, vectorized=True, n_resamples=n_resamples,
                          confidence_level=confidence, method="percentile",
                          rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def probability_of_improvement(x_per_task, y_per_task) -> float:
    """P(X > Y): chance a random run of X beats a random run of Y on a random task.

    Agarwal et al. 2021, Sec. 4.4: per task the Mann-Whitney U statistic over n_x * n_y
    (ties count 1/2), averaged over the tasks given (pass only tasks both methods have).
    """
    per_task = []
    for x, y in zip(x_per_task, y_per_task):
        x, y = np.asarray(x, float), np.asarray(y, float)
        u = stats.mannwhitneyu(x, y, alternative="two-sided").statistic
        per_task.append(u / (len(x) * len(y)))
    return float(np.mean(per_task)) if per_task else float("nan")


def _poi_stat(*samples, axis=-1):
    # samples = x_1..x_T, y_1..y_T; U / (n_x n_y) via all pairwise comparisons, vectorised.
    half = len(samples) // 2
    per_task = []
    for x, y in zip(samples[:half], samples[half:]):
        gt = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
        eq = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
        per_task.append(gt + 0.5 * eq)
    return np.mean(per_task, axis=0)


def probability_of_improvement_ci(x_per_task, y_per_task, confidence: float = CONFIDENCE,
                                  n_resamples: int = N_RESAMPLES, seed: int = SEED) -> tuple[float, float]:
    """Stratified-bootstrap CI of probability_of_improvement (Agarwal et al. 2021, Sec. 4.4).

    Runs of X and of Y are resampled independently within each task; (nan, nan) unless every
    task has at least 2 runs of each method.
    """
    samples = [np.asarray(s, float).ravel() for s in list(x_per_task) + list(y_per_task)]
    if not samples or min(len(s) for s in samples) < 2:
        return float("nan"), float("nan")
    res = stats.bootstrap(samples, _poi_stat, paired=False, vectorized=True, n_resamples=n_resamples,
                          confidence_level=confidence, method="percentile",
                          rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)

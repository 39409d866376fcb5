"""The measured coverage of the pages' interval of a difference of means (part of `make table`).

Simulates seeds from two distributions, normal and bimodal like cartpole_swingup's seeds at 100k (DrQ-v2's
published seeds there: 168, 210, 358 and seven at 750-824), builds each interval method's 95% interval of the
difference of means at each seed count, and counts how often it holds the true difference. Both sides draw from
the same distribution, so the true difference is 0 (every method here shifts with the data, so any true
difference gives the same coverage). Paired draws are independent per seed: no correlation between the two runs
of one seed is assumed.

Methods: the percentile bootstrap the pages used before (each side resampled on its own), Welch's t-interval,
the paired t-interval, and the Welch-Satterthwaite interval of a difference of means over the six tasks, n seeds
a side on each (analysis.stats, the functions the pages call). Each cell (method, distribution,
counts) draws from a generator seeded by (SEED, the cell), so any cell can be recomputed alone.

Writes results/coverage.csv and results/figures/coverage.png.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from analysis import stats

SEED = 0
SIMULATIONS = {"percentile bootstrap": 2_000, stats.DIFFERENCE_METHOD: 20_000, stats.PAIRED_METHOD: 20_000,
               stats.AGGREGATE_METHOD: 20_000, stats.ONE_MEAN_METHOD: 20_000}
ONE_MEAN = (stats.ONE_MEAN_METHOD,)  # intervals of one mean: n_y is 0 in their cells
AGGREGATE_TASKS = 6  # the aggregate's interval is of the mean over the paper's six tasks (its Fig. 3)
BOOTSTRAP_RESAMPLES = 1_000
# distribution -> (weight, mean, sd) of each normal component
DISTRIBUTIONS = {
    "normal": ((1.0, 600.0, 150.0),),
    "bimodal": ((0.3, 200.0, 40.0), (0.7, 790.0, 30.0)),
}
DISTRIBUTION_WORDS = {"normal": "normal (mean 600, sd 150)",
                      "bimodal": "bimodal (30% around 200 with sd 40, 70% around 790 with sd 30)"}
LARGEST = 10  # the other side's seed count in the unequal cells (DrQ-v2 publishes 10 seeds)
COLUMNS = ["method", "distribution", "n_x", "n_y", "coverage", "simulations", "resamples", "seed"]


def counts(method: str) -> list[tuple[int, int]]:
    """The seed counts simulated: n v n from 3 to LARGEST, and for Welch's interval n v LARGEST too (the
    bootstrap, far from nominal at every n v n, is spared the slower unequal cells)."""
    if method in ONE_MEAN:
        return [(n, 0) for n in range(3, LARGEST + 1)]
    equal = [(n, n) for n in range(3, LARGEST + 1)]
    return equal if method != stats.DIFFERENCE_METHOD else equal + [(n, LARGEST) for n in range(3, LARGEST)]


def draw(rng: np.random.Generator, distribution: str, shape: tuple[int, int]) -> np.ndarray:
    parts = DISTRIBUTIONS[distribution]
    which = rng.choice(len(parts), size=shape, p=[w for w, *_ in parts])
    means, sds = np.array([m for _, m, _ in parts]), np.array([s for *_, s in parts])
    return rng.normal(means[which], sds[which])


def percentile_bootstrap(x: np.ndarray, y: np.ndarray, rng: np.random.Generator, chunk: int = 500):
    """Per row, the 95% percentile bootstrap interval of mean(x) - mean(y), each side resampled on its own."""
    lows, highs = [], []
    for i in range(0, len(x), chunk):
        xs, ys = x[i:i + chunk], y[i:i + chunk]
        bx = np.take_along_axis(xs[:, None, :], rng.integers(0, xs.shape[1], (len(xs), BOOTSTRAP_RESAMPLES,
                                                                              xs.shape[1])), -1).mean(-1)
        by = np.take_along_axis(ys[:, None, :], rng.integers(0, ys.shape[1], (len(ys), BOOTSTRAP_RESAMPLES,
                                                                              ys.shape[1])), -1).mean(-1)
        tail = 100 * (1 - stats.CONFIDENCE) / 2
        low, high = np.percentile(bx - by, [tail, 100 - tail], axis=1)
        lows.append(low)
        highs.append(high)
    return np.concatenate(lows), np.concatenate(highs)


def coverage(method: str, distribution: str, n_x: int, n_y: int) -> dict:
    """One cell of the record: the share of simulated intervals that hold the true difference (0)."""
    methods = list(SIMULATIONS)
    rng = np.random.default_rng([SEED, methods.index(method), list(DISTRIBUTIONS).index(distribution), n_x, n_y])
    runs = SIMULATIONS[method]
    x, y = draw(rng, distribution, (runs, n_x)), draw(rng, distribution, (runs, n_y))
    truth = 0.0
    if method in ONE_MEAN:  # the interval of x's mean, against the distribution's own
        truth = sum(w * m for w, m, _ in DISTRIBUTIONS[distribution])
        low, high = stats.mean_interval(x)
    elif method == "percentile bootstrap":
        low, high = percentile_bootstrap(x, y, rng)
    elif method == stats.AGGREGATE_METHOD:  # n seeds a side on each of the six tasks
        x, y = (np.stack([s, *(draw(rng, distribution, s.shape) for _ in range(AGGREGATE_TASKS - 1))]) for s in (x, y))
        low, high = stats.aggregate_interval(list(x), list(y))
    else:
        low, high = (stats.paired_interval if method == stats.PAIRED_METHOD else stats.welch_interval)(x, y)
    return {"method": method, "distribution": distribution, "n_x": n_x, "n_y": n_y,
            "coverage": float(np.mean((low <= truth) & (high >= truth))), "simulations": runs,
            "resamples": BOOTSTRAP_RESAMPLES if method == "percentile bootstrap" else 0, "seed": SEED}


@cache  # a fixed seed gives one record: computed once per process (the tests write many tables)
def _record() -> pd.DataFrame:
    rows = [coverage(m, d, nx, ny) for m in SIMULATIONS for d in DISTRIBUTIONS for nx, ny in counts(m)]
    return pd.DataFrame(rows, columns=COLUMNS)


def record() -> pd.DataFrame:
    """Every cell: methods x distributions x counts()."""
    return _record().copy()


def _at(rec: pd.DataFrame, method: str, distribution: str, n_x: int, n_y: int) -> float:
    hit = rec[(rec["method"] == method) & (rec["distribution"] == distribution) & (rec["n_x"] == n_x)
              & (rec["n_y"] == n_y)]
    return float(hit["coverage"].iloc[0])


def _cells(rec: pd.DataFrame, method: str, pairs) -> str:
    return "; ".join(f"{nx} v {ny}: " + ", ".join(f"{100 * _at(rec, method, d, nx, ny):.1f}% {d}"
                                                 for d in DISTRIBUTIONS) for nx, ny in pairs)


def summary_text(rec: pd.DataFrame) -> str:
    """The measured coverage the pages state, every number read from the record."""
    m = stats.MIN_SEEDS
    welch = _cells(rec, stats.DIFFERENCE_METHOD, [(m, m), (m, LARGEST), (LARGEST, LARGEST)])
    sims = {method: rec.loc[rec["method"] == method, "simulations"].iloc[0] for method in SIMULATIONS}
    return (f"Measured coverage of the nominal {100 * stats.CONFIDENCE:.0f}% interval of a difference of means "
            f"(`results/coverage.csv`, `results/figures/coverage.png`; seeds drawn from a "
            f"{DISTRIBUTION_WORDS['normal']} and a {DISTRIBUTION_WORDS['bimodal']} distribution, like "
            f"cartpole_swingup's; simulation seed {SEED}): {stats.DIFFERENCE_METHOD} "
            f"({sims[stats.DIFFERENCE_METHOD]} simulations) {welch}; "
            f"the {stats.PAIRED_METHOD} {_cells(rec, stats.PAIRED_METHOD, [(m, m), (LARGEST, LARGEST)])}; the "
            f"{stats.AGGREGATE_METHOD} of the mean over {AGGREGATE_TASKS} tasks (n seeds a side on each) "
            f"{_cells(rec, stats.AGGREGATE_METHOD, [(m, m), (LARGEST, LARGEST)])}. Below "
            f"{m} seeds a side Welch's interval strays more than {100 * stats.COVERAGE_TOLERANCE:.0f} points from "
            f"nominal on bimodal seeds ({_cells(rec, stats.DIFFERENCE_METHOD, [(5, 5)])}), and the percentile "
            f"bootstrap used before ({sims['percentile bootstrap']} simulations of {BOOTSTRAP_RESAMPLES} "
            f"resamples) covers {_cells(rec, 'percentile bootstrap', [(5, 5), (m, m)])}. An interval of one mean "
            f"(our cell beside the paper's number, a curve's band) is the {stats.ONE_MEAN_METHOD}, shown from "
            f"{stats.ONE_MEAN_MIN_SEEDS} seeds: {_one_mean_cells(rec, [m, stats.ONE_MEAN_MIN_SEEDS])}.")


def _one_mean_cells(rec: pd.DataFrame, seeds) -> str:
    return "; ".join(f"n = {n}: " + ", ".join(f"{100 * _at(rec, stats.ONE_MEAN_METHOD, d, n, 0):.1f}% {d}"
                                              for d in DISTRIBUTIONS) for n in seeds)


def plot(rec: pd.DataFrame, path: Path) -> Path:
    """Coverage against seeds per side, one panel per distribution."""
    fig, axes = plt.subplots(1, len(DISTRIBUTIONS), figsize=(11, 4), sharey=True, layout="constrained")
    styles = {"percentile bootstrap": "#d62728", stats.DIFFERENCE_METHOD: "#1f77b4", stats.PAIRED_METHOD: "#2ca02c",
              stats.AGGREGATE_METHOD: "#9467bd", stats.ONE_MEAN_METHOD: "#8c564b"}
    for ax, distribution in zip(axes, DISTRIBUTIONS):
        sel = rec[rec["distribution"] == distribution]
        for method, color in styles.items():
            if method in ONE_MEAN:
                one = sel[sel["method"] == method]
                ax.plot(one["n_x"], one["coverage"], "^:", color=color, label=f"{method}, one mean of n")
                continue
            equal = sel[(sel["method"] == method) & (sel["n_x"] == sel["n_y"])]
            ax.plot(equal["n_x"], equal["coverage"], "o-", color=color, label=f"{method}, n v n")
            other = sel[(sel["method"] == method) & (sel["n_y"] == LARGEST) & (sel["n_x"] < LARGEST)]
            if len(other):
                ax.plot(other["n_x"], other["coverage"], "s--", color=color, mfc="white",
                        label=f"{method}, n v {LARGEST}")
        tol = stats.COVERAGE_TOLERANCE
        ax.axhspan(stats.CONFIDENCE - tol, stats.CONFIDENCE + tol, color="0.85", zorder=0,
                   label=f"nominal {100 * stats.CONFIDENCE:.0f}% ± {100 * tol:.0f} points")
        ax.axvline(stats.MIN_SEEDS, color="0.3", ls=":", label=f"the pages' minimum: {stats.MIN_SEEDS} seeds")
        ax.axvline(stats.ONE_MEAN_MIN_SEEDS, color="#8c564b", ls=":", lw=0.8,
                   label=f"one mean's minimum: {stats.ONE_MEAN_MIN_SEEDS} seeds")
        ax.set_title(DISTRIBUTION_WORDS[distribution], fontsize=9)
        ax.set_xlabel("seeds per side (n)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("coverage of the true difference (or mean)")
    axes[0].set_ylim(0.75, 1.0)
    axes[-1].legend(fontsize=7, loc="lower right")
    fig.suptitle(f"Coverage of the pages' nominal {100 * stats.CONFIDENCE:.0f}% intervals "
                 f"(simulation seed {SEED}; results/coverage.csv)", fontsize=10)
    fig.savefig(path, dpi=150, metadata={"Software": None})
    plt.close(fig)
    return path


def report(out: Path, figures: Path) -> tuple[pd.DataFrame, list[Path]]:
    """results/coverage.csv and figures/coverage.png; returns the record and the paths."""
    rec = record()
    figures.mkdir(parents=True, exist_ok=True)
    path = out / "coverage.csv"
    rec.to_csv(path, index=False, float_format="%.4f")
    return rec, [path, plot(rec, figures / "coverage.png")]

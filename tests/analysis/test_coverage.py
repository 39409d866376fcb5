"""The measured coverage of the pages' intervals (of a difference of means, of a six-task mean, of one mean), and the
pages that state it."""

import re
from pathlib import Path

import pandas as pd
import pytest

from analysis import claims, coverage, stats, verdict

ROOT = Path(__file__).resolve().parents[2]
RULE_COUNTS = [(stats.MIN_SEEDS, stats.MIN_SEEDS), (stats.MIN_SEEDS, coverage.LARGEST),
               (coverage.LARGEST, coverage.LARGEST)]


@pytest.fixture(scope="module")
def measured():
    """The cells the pages rest on, simulated afresh (each cell seeds its own generator)."""
    cells = [(stats.DIFFERENCE_METHOD, nx, ny) for nx, ny in RULE_COUNTS + [(5, 5), (5, coverage.LARGEST)]]
    cells += [(stats.PAIRED_METHOD, n, n) for n in (stats.MIN_SEEDS, coverage.LARGEST)]
    cells += [("percentile bootstrap", 5, 5)]
    cells += [(stats.AGGREGATE_METHOD, stats.MIN_SEEDS, stats.MIN_SEEDS)]
    cells += [(stats.ONE_MEAN_METHOD, n, 0) for n in (stats.MIN_SEEDS, stats.ONE_MEAN_MIN_SEEDS)]
    return pd.DataFrame([coverage.coverage(m, d, nx, ny) for m, nx, ny in cells for d in coverage.DISTRIBUTIONS])


def _at(rec, method, distribution, n_x, n_y):
    return coverage._at(rec, method, distribution, n_x, n_y)


@pytest.mark.parametrize("distribution", list(coverage.DISTRIBUTIONS))
def test_the_pages_intervals_cover_within_two_points_at_the_counts_the_rule_allows(measured, distribution):
    tol = stats.COVERAGE_TOLERANCE
    for n_x, n_y in RULE_COUNTS:
        assert abs(_at(measured, stats.DIFFERENCE_METHOD, distribution, n_x, n_y) - stats.CONFIDENCE) <= tol
    for n in (stats.MIN_SEEDS, coverage.LARGEST):
        assert abs(_at(measured, stats.PAIRED_METHOD, distribution, n, n) - stats.CONFIDENCE) <= tol
    assert abs(_at(measured, stats.AGGREGATE_METHOD, distribution, stats.MIN_SEEDS, stats.MIN_SEEDS)
               - stats.CONFIDENCE) <= tol
    assert abs(_at(measured, stats.ONE_MEAN_METHOD, distribution, stats.ONE_MEAN_MIN_SEEDS, 0)
               - stats.CONFIDENCE) <= tol
    # the percentile bootstrap the pages used before misses nominal at 5 v 5 on both distributions
    assert _at(measured, "percentile bootstrap", distribution, 5, 5) < stats.CONFIDENCE - tol


def test_five_seeds_a_side_is_too_few_on_bimodal_seeds(measured):
    # why the rule's minimum is above 5: Welch's interval over-covers bimodal seeds at 5 v 5
    assert _at(measured, stats.DIFFERENCE_METHOD, "bimodal", 5, 5) > stats.CONFIDENCE + stats.COVERAGE_TOLERANCE


def test_one_mean_needs_more_seeds_than_a_difference_on_bimodal_seeds(measured):
    # why an interval of one mean waits for more seeds: at the rule's seven it under-covers bimodal seeds
    assert _at(measured, stats.ONE_MEAN_METHOD, "bimodal", stats.MIN_SEEDS, 0) < \
        stats.CONFIDENCE - stats.COVERAGE_TOLERANCE


def test_the_one_mean_minimum_is_the_fewest_seeds_from_which_the_record_covers_within_two_points():
    committed = pd.read_csv(ROOT / "results" / "coverage.csv")
    one = committed[committed["method"] == stats.ONE_MEAN_METHOD]
    within = (one["coverage"] - stats.CONFIDENCE).abs() <= stats.COVERAGE_TOLERANCE
    fewest = min(n for n in sorted(set(one["n_x"])) if within[one["n_x"] >= n].all())
    assert fewest == stats.ONE_MEAN_MIN_SEEDS


def test_the_committed_record_is_what_the_simulation_writes(measured):
    committed = pd.read_csv(ROOT / "results" / "coverage.csv")
    assert list(committed.columns) == coverage.COLUMNS
    for r in measured.itertuples():
        assert _at(committed, r.method, r.distribution, r.n_x, r.n_y) == pytest.approx(r.coverage, abs=5e-5)
    assert set(committed["seed"]) == {coverage.SEED}


def test_the_simulated_bimodal_seeds_look_like_cartpoles():
    import numpy as np

    seeds = coverage.draw(np.random.default_rng(0), "bimodal", (1, 10_000))[0]
    low = seeds < 500
    assert low.mean() == pytest.approx(0.3, abs=0.02) and seeds[~low].mean() == pytest.approx(790, abs=3)


def _flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def test_docs_state_the_rule_and_the_coverage_as_the_code_applies_them():
    doc = _flat((ROOT / "docs" / "results.md").read_text())
    committed = pd.read_csv(ROOT / "results" / "coverage.csv")
    assert f"at least {stats.MIN_SEEDS} seeds" in doc
    assert stats.DIFFERENCE_METHOD in doc and stats.PAIRED_METHOD in doc and stats.DIFFERENCE_SIGN in doc
    assert stats.AGGREGATE_METHOD in doc and f"X - {verdict.MATCH_FRACTION:g} Y" in doc
    assert f"at least {100 * verdict.MATCH_FRACTION:.0f}% of Y's score" in doc
    assert _flat(coverage.summary_text(committed)) in doc
    found = {int(n) for n in re.findall(r"at least (\d+) seeds", doc)}
    assert found == {stats.MIN_SEEDS}, "every minimum the doc states is the code's"
    assert f"{stats.ONE_MEAN_METHOD}, shown from {stats.ONE_MEAN_MIN_SEEDS} seeds" in doc


def test_the_ledger_states_the_measured_coverage_and_links_its_figure(tmp_path):
    committed = pd.read_csv(ROOT / "results" / "coverage.csv")
    md = (ROOT / "results" / "claims.md").read_text()
    assert coverage.summary_text(committed) in md and "(figures/coverage.png)" in md
    assert claims.VERDICT_RULE in md

"""The rule of one comparison: relative thresholds, per-cell and six-task verdicts, the power estimate, the
paper's own numbers held to the same rule."""

import numpy as np
import pytest

from analysis import stats, verdict

SEVEN = np.arange(-30.0, 31.0, 10.0)  # seven seeds' offsets around a mean: sd 21.6


def test_seeds_needed_at_cartpoles_spread_for_a_gap_of_the_papers_size():
    # ccfdm_code's and curl's seed sds on cartpole_swingup (177, 216), the paper's CCFDM 785 against CURL 592
    assert verdict.seeds_needed(177.0 ** 2 + 216.0 ** 2, 785.0 - 592.0) == 17  # 7.85 (177^2 + 216^2) / 193^2 = 16.4
    # a gap the power estimate would decide at 2 seeds still needs the rule's minimum
    assert verdict.seeds_needed(2 * 20.0 ** 2, 369.0) == stats.MIN_SEEDS
    assert np.isnan(verdict.seeds_needed(np.nan, 193.0)) and np.isnan(verdict.seeds_needed(2.0, -5.0))


@pytest.mark.parametrize("x, y, relation, said", [
    (700 + SEVEN, 500 + SEVEN, "beats", "supported"),
    (500 + SEVEN, 700 + SEVEN, "beats", "contradicted"),
    (600 + 10 * SEVEN, 600 - 10 * SEVEN, "beats", "undecided"),  # the interval holds 0
    ((700 + SEVEN)[:5], (500 + SEVEN)[:5], "beats", "undecided"),  # five seeds: below the rule
    ([700.0], [], "beats", "untested"),
])
def test_one_cells_verdict_follows_the_rule(x, y, relation, said):
    got = verdict.cell(np.array(x, float), np.array(y, float), relation)
    assert got["verdict"] == said
    assert np.isnan(got["ci_low"]) == (len(x) < stats.MIN_SEEDS or not len(y))
    if len(x) >= stats.MIN_SEEDS:
        assert (got["ci_low"], got["ci_high"]) == pytest.approx(stats.welch_interval(x, y))
        assert 0.0 <= got["prob"] <= 1.0


@pytest.mark.parametrize("scale", [1.0, 0.3])  # a task scored near 1000 and one scored near 300
def test_matches_is_relative_to_the_tasks_scale(scale):
    def said(share):
        y = scale * (900 + SEVEN / 3)
        return verdict.cell(share * y, y, "matches")["verdict"]
    assert said(0.95) == "supported" and said(0.80) == "contradicted", "5% short matches, 20% short does not"
    # an absolute margin of 100 points would call 300 against 360 a match; a 17% shortfall is not one
    assert verdict.cell(300 + SEVEN / 3, 360 + SEVEN / 3, "matches")["verdict"] == "contradicted"
    assert verdict.statistic_name("matches") == f"X - {verdict.MATCH_FRACTION:g} Y" and \
        verdict.statistic_name("beats") == "X - Y"


def test_against_an_ablation_on_the_same_seeds_the_cell_is_paired():
    base = np.array([300.0, 450, 600, 750, 900, 500, 650])
    ablation = base - np.array([30.0, 33, 28, 31, 29, 32, 27])  # each seed loses about 30 without the part
    independent = verdict.cell(base, ablation, "beats")
    paired = verdict.cell(base, ablation, "beats", paired=True)
    assert independent["verdict"] == "undecided" and paired["verdict"] == "supported", "the spread hides it unpaired"
    assert (paired["ci_low"], paired["ci_high"]) == pytest.approx(stats.paired_interval(base, ablation))


def test_the_six_task_mean_is_read_on_the_aggregate_and_untested_without_every_task():
    # X falls short of Y on two tasks but reaches 90% of Y's six-task mean
    ys = [900 + SEVEN, 800 + SEVEN, 950 + SEVEN, 700 + SEVEN, 900 + SEVEN, 950 + SEVEN]
    xs = [880 + SEVEN, 650 + SEVEN, 940 + SEVEN, 560 + SEVEN, 880 + SEVEN, 950 + SEVEN]
    per_task = [verdict.cell(x, y, "matches")["verdict"] for x, y in zip(xs, ys)]
    assert "contradicted" in per_task
    mean = verdict.aggregate(xs, ys, "matches")
    assert mean["verdict"] == "supported"
    assert mean["statistic"] == pytest.approx(np.mean([x.mean() for x in xs]) - 0.9 * np.mean([y.mean() for y in ys]))
    assert (mean["ci_low"], mean["ci_high"]) == pytest.approx(stats.aggregate_interval(xs, ys, factor=0.9))
    assert verdict.aggregate(xs[:5] + [np.array([])], ys, "matches")["verdict"] == "untested"
    assert verdict.aggregate([x[:5] for x in xs], ys, "matches")["verdict"] == "undecided"


def test_the_papers_own_numbers_are_held_to_the_same_rule():
    # Table 1, 100k: cheetah_run CCFDM 274 ± 98 against SAC-CURL 307 ± 48; reacher_easy 811 ± 220 against 517 ± 113
    cheetah = verdict.paper_comparison([(274.0, 98.0)], [(307.0, 48.0)], "beats")
    assert cheetah["paper_statistic"] == -33 and cheetah["paper_direction"] == "against"
    assert cheetah["paper_verdict"] == "undecided" and np.isnan(cheetah["paper_seeds_needed"])
    reacher = verdict.paper_comparison([(811.0, 220.0)], [(517.0, 113.0)], "beats")
    assert reacher["paper_direction"] == "for" and reacher["paper_seeds_needed"] == stats.MIN_SEEDS  # 5.6 by n
    assert verdict.paper_comparison([(np.nan, np.nan)], [(1.0, 1.0)], "beats")["paper_verdict"] == ""


def test_counts_of_a_scope_leave_the_rest_untested():
    count = verdict.counts(["supported", "undecided", "supported"], 12)
    assert count == {"supported": 2, "contradicted": 0, "undecided": 1, "untested": 9}
    assert verdict.counts_text(count, 12) == "supported on 2, contradicted on 0, undecided on 1, untested on 9 of 12"

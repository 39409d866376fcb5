"""The claims ledger: one verdict rule, a plain power estimate, like-with-like ablation rows, the paper beside."""

import numpy as np
import pandas as pd
import pytest

from analysis import claims, stats
from analysis.table import main


def test_seeds_needed_at_cartpoles_spread_for_a_gap_of_the_papers_size():
    # ccfdm_code's and curl's seed sds on cartpole_swingup (177, 216), the paper's CCFDM 785 against CURL 592
    assert claims.seeds_needed(177.0, 216.0, 785.0 - 592.0) == 17  # (1.96 + 0.84)^2 (177^2 + 216^2) / 193^2 = 16.4
    # a gap the power estimate would decide at 2 seeds still needs the rule's minimum
    assert claims.seeds_needed(20.0, 20.0, 369.0) == stats.MIN_SEEDS
    assert np.isnan(claims.seeds_needed(177.0, np.nan, 193.0)) and np.isnan(claims.seeds_needed(1.0, 1.0, -5.0))


@pytest.mark.parametrize("x, y, threshold, verdict", [
    ([700, 710, 720, 730, 740, 750, 760], [500, 510, 520, 530, 540, 550, 560], 0.0, "supported"),
    ([500, 510, 520, 530, 540, 550, 560], [700, 710, 720, 730, 740, 750, 760], 0.0, "contradicted"),
    ([500, 710, 520, 730, 540, 750, 560], [700, 510, 720, 530, 740, 550, 760], 0.0, "undecided"),  # holds 0
    ([700, 710, 720, 730, 740], [500, 510, 520, 530, 540], 0.0, "undecided"),  # five seeds: below the rule
    ([650, 660, 670, 680, 690, 700, 710], [700, 710, 720, 730, 740, 750, 760], -100.0, "supported"),  # "matches"
    ([700], [], 0.0, "untested"),
])
def test_one_rows_verdict_follows_the_rule(x, y, threshold, verdict):
    got, low, high, prob = claims.row_verdict(np.array(x, float), np.array(y, float), threshold)
    assert got == verdict
    assert np.isnan(low) == (len(x) < stats.MIN_SEEDS or not len(y))
    if len(x) >= stats.MIN_SEEDS:
        assert (low, high) == pytest.approx(stats.welch_interval(x, y)) and 0.0 <= prob <= 1.0


def test_against_an_ablation_on_the_same_seeds_the_row_is_paired():
    base = np.array([300.0, 450, 600, 750, 900, 500, 650])
    ablation = base - np.array([30.0, 33, 28, 31, 29, 32, 27])  # each seed loses about 30 without the part
    independent = claims.row_verdict(base, ablation, 0.0)
    paired = claims.row_verdict(base, ablation, 0.0, paired=True)
    assert independent[0] == "undecided" and paired[0] == "supported", "the seeds' spread hides the gap unpaired"
    assert (paired[1], paired[2]) == pytest.approx(stats.paired_interval(base, ablation))


def test_a_claim_of_every_task_needs_every_task_and_falls_with_any():
    claim = next(c for c in claims.CLAIMS if c.key == "beats_curl")
    one = pd.DataFrame({"env_steps": [100_000], "task": ["cartpole_swingup"], "verdict": ["supported"]})
    assert claims.claim_verdict(claim, one) == "undecided", "one task of six"
    two = pd.concat([one, one.assign(task="reacher_easy", verdict="contradicted")])
    assert claims.claim_verdict(claim, two) == "contradicted"
    ablation = next(c for c in claims.CLAIMS if c.key == "fdm_helps")
    assert claims.claim_verdict(ablation, one) == "supported"
    assert claims.claim_verdict(ablation, two) == "undecided", "one task for, one against"
    assert claims.claim_verdict(ablation, one.assign(verdict="untested")) == "untested"


def test_the_ledger_reads_the_runs_like_with_like_and_sets_our_cells_beside_the_papers(tmp_path, make_run):
    root = tmp_path / "runs"
    for seed, (code, curl) in enumerate(((733.3, 453.0), (427.4, 773.6), (735.7, 362.6)), 1):
        make_run(root, "cartpole_swingup", "ccfdm_code", seed, 100_000, {100_000: code})
        make_run(root, "cartpole_swingup", "curl", seed, 100_000, {100_000: curl})
    make_run(root, "cartpole_swingup", "ccfdm_code+no_fdm", 1, 100_000, {100_000: 826.2})
    out = tmp_path / "out"
    assert main(["--runs", str(root), "--out", str(out), "--no-external"]) == 0
    md = (out / "claims.md").read_text()
    assert claims.VERDICT_RULE in md and claims.POWER_RULE in md
    assert "| 100k | cartpole_swingup | ccfdm_code | curl | n = 3: 733, 427, 736 | n = 3: 453, 774, 363 | 102 | " \
           "n = 3 vs 3 < 7 seeds: no interval | - | undecided | 17 (paper gap) |" in md
    # one tested cell of the claim's twelve (six tasks at two budgets)
    assert "| curl | **undecided** | 1 / 12 |" in md and "| drq | **untested** | 0 / 12 |" in md
    # against its own ablation the preset is read on the seeds both have: seed 1 only
    assert "| ccfdm_code | ccfdm_code+no_fdm | n = 1: 733 | n = 1: 826 | -93 |" in md
    assert "## matches_drq: untested" in md and "## beats_curl: undecided" in md
    assert "| ccfdm_code | 100k | cartpole_swingup | n = 3: 733, 427, 736 (mean 632) | n = 3 < 7 seeds: no " \
           "interval | 785 ± 87 | -153 | undecided |" in md
    csv = pd.read_csv(out / "claims.csv")
    row = csv[(csv["claim"] == "beats_curl")].iloc[0]
    assert row["verdict"] == "undecided" and row["claim_verdict"] == "undecided" and row["seeds_needed"] == 17
    # no ccfdm run nor its batch ablation, and no generalization run: no row, untested
    assert set(csv["claim"]) == {c.key for c in claims.CLAIMS} - {"larger_batch_helps", "generalizes_better"}
    assert "## larger_batch_helps: untested" in md and "## generalizes_better: untested" in md

"""The claims ledger: claims in the paper's scope, verdicts per preset, like-with-like ablation rows, the paper's
own numbers under the same rule, our cells beside the paper's."""

import numpy as np
import pandas as pd

from analysis import BUDGETS, TASKS, claims, reference_dir, verdict
from analysis.collect import load_paper
from analysis.table import main

SEVEN = np.arange(-30.0, 31.0, 10.0)
PAPER = load_paper(reference_dir() / "paper_table1.csv")


def _claim(key: str) -> claims.Claim:
    return next(c for c in claims.CLAIMS if c.key == key)


def _scores(cells: dict[tuple[str, str, int], float]) -> pd.DataFrame:
    """Seven seeds per (method, task, budget) around the given mean."""
    return pd.DataFrame([{"method": m, "task": t, "env_steps": b, "seed": s + 1, "score": mean + SEVEN[s]}
                         for (m, t, b), mean in cells.items() for s in range(len(SEVEN))])


def test_a_claim_of_every_task_is_per_preset_never_pooled():
    # ccfdm_code beats curl on the six tasks at 100k, ccfdm on the six at 500k: together all twelve cells
    cells = {("ccfdm_code", t, 100_000): 800.0 for t in TASKS} | {("ccfdm", t, 500_000): 800.0 for t in TASKS}
    cells |= {("curl", t, b): 600.0 for t in TASKS for b in BUDGETS}
    claim = _claim("beats_curl")
    rows = pd.DataFrame(claims.evidence_rows(claim, _scores(cells), PAPER), columns=claims.COLUMNS)
    for preset in ("ccfdm", "ccfdm_code"):
        count = claims.preset_counts(claim, rows, preset)
        assert count == {"supported": 6, "contradicted": 0, "undecided": 0, "untested": 6}
        assert claims.claim_verdict(claim, count) == "undecided", "six cells of twelve do not make 'in all tasks'"
    cells[("curl", TASKS[0], 100_000)] = 900.0
    rows = pd.DataFrame(claims.evidence_rows(claim, _scores(cells), PAPER), columns=claims.COLUMNS)
    assert claims.claim_verdict(claim, claims.preset_counts(claim, rows, "ccfdm_code")) == "contradicted"


def test_an_aggregate_claim_is_read_on_the_six_task_mean():
    claim = _claim("nearly_sac_state")
    assert claim.scope == "aggregate" and claim.relation == "matches"
    # 5% short of SAC-State on every task at 100k: each cell and the mean reach 90% of it
    cells = {("ccfdm_code", t, 100_000): 760.0 for t in TASKS} | {("sac_state", t, 100_000): 800.0 for t in TASKS}
    rows = pd.DataFrame(claims.evidence_rows(claim, _scores(cells), PAPER), columns=claims.COLUMNS)
    assert list(rows["task"]) == [claims.AGGREGATE_TASK] and rows["verdict"].iloc[0] == "supported"
    assert rows["statistic"].iloc[0] == 760.0 - verdict.MATCH_FRACTION * 800.0
    count = claims.preset_counts(claim, rows, "ccfdm_code")
    assert count["supported"] == 1 and count["untested"] == 1
    assert claims.claim_verdict(claim, count) == "undecided", "one budget of two"


def test_the_fdm_row_sets_two_configs_apart_that_differ_in_the_fdm_alone():
    claim = _claim("fdm_helps")
    assert claim.sides("ccfdm_code") == ("ccfdm_code+no_curiosity", "ccfdm_code+no_fdm") and claim.paired
    assert "forward model alone" in claim.differs_in


def test_the_papers_own_table_is_held_to_its_claims():
    paper = PAPER
    line = claims.paper_line(_claim("beats_curl"), paper)
    assert "undecided on 12" in line and "against the claim on 1 of 12: 100k cheetah_run (274 against 307" in line
    assert "500k cheetah_run (552 against 660" in claims.paper_line(_claim("matches_drq"), paper)
    aggregate = claims.paper_cells(_claim("nearly_sac_state"), paper)
    assert [r["paper_direction"] for _, r, *_ in aggregate] == ["for", "for"], "the paper's mean reaches 90%"
    assert "no number" in claims.paper_line(_claim("curiosity_helps"), paper)


def test_the_ledger_reads_the_runs_like_with_like_and_sets_our_cells_beside_the_papers(tmp_path, make_run):
    root = tmp_path / "runs"
    for seed, (code, curl) in enumerate(((733.3, 453.0), (427.4, 773.6), (735.7, 362.6)), 1):
        make_run(root, "cartpole_swingup", "ccfdm_code", seed, 100_000, {100_000: code})
        make_run(root, "cartpole_swingup", "curl", seed, 100_000, {100_000: curl})
    make_run(root, "cartpole_swingup", "ccfdm_code+no_curiosity", 1, 100_000, {100_000: 678.0})
    make_run(root, "cartpole_swingup", "ccfdm_code+no_fdm", 1, 100_000, {100_000: 826.2})
    out = tmp_path / "out"
    assert main(["--runs", str(root), "--out", str(out), "--no-external"]) == 0
    md = (out / "claims.md").read_text()
    assert claims.VERDICT_RULE in md and verdict.POWER_RULE in md and claims.PAPER_RULE in md
    assert "| 100k | cartpole_swingup | ccfdm_code | curl | n = 3: 733, 427, 736 | n = 3: 453, 774, 363 | 102 | " \
           "n = 3 vs 3 < 7 seeds: no interval | - | undecided | 17 (paper gap) | 193: undecided (n = 5 vs 5 < 7 " \
           "seeds), its means for the claim | 8 |" in md
    assert "| ccfdm_code | curl | every task | supported on 0, contradicted on 0, undecided on 1, untested on 11 " \
           "of 12 | **undecided** |" in md
    # the base against its ablation on the seeds both have (seed 1), and the FDM alone between two ablations
    assert "| ccfdm_code | ccfdm_code+no_curiosity | n = 1: 733 | n = 1: 678 | 55 |" in md
    assert "| ccfdm_code+no_curiosity | ccfdm_code+no_fdm | n = 1: 678 | n = 1: 826 | -148 |" in md
    assert "| ccfdm_code | 100k | cartpole_swingup | n = 3: 733, 427, 736 (mean 632) | n = 3 < 8 seeds: no " \
           "interval | 785 ± 87 | -153 | undecided |" in md
    csv = pd.read_csv(out / "claims.csv")
    row = csv[(csv["claim"] == "beats_curl")].iloc[0]
    assert row["verdict"] == "undecided" and row["claim_verdict"] == "undecided" and row["seeds_needed"] == 17
    assert row["paper_statistic"] == 193 and row["paper_direction"] == "for"
    # no ccfdm run nor its batch ablation, and no generalization run: no row, untested
    assert set(csv["claim"]) == {c.key for c in claims.CLAIMS} - {"larger_batch_helps", "generalizes_better"}
    assert "| larger_batch_helps: batch 512 beats batch 128 | ccfdm | ccfdm+batch_size_128 | any | supported on " \
           "0, contradicted on 0, undecided on 0, untested on 12 of 12 | **untested** | no number |" in md

"""The ablation table: each ablation beside its base on the same task, budget and seeds."""

import json

import pandas as pd
import pytest

from analysis.ablation_table import ablation_rows, render_md, split_ablation
from analysis.runs import load_runs, scores_at_budget


def test_labels_split_into_base_and_their_last_ablation():
    assert split_ablation("ccfdm_code+no_fdm") == ("ccfdm_code", "no_fdm")
    assert split_ablation("ccfdm+batch_size_128+schedule_merged") == ("ccfdm+batch_size_128", "schedule_merged")
    assert split_ablation("ccfdm_code") is None and split_ablation("curl+bf16") is None


def test_each_ablation_is_compared_on_the_seeds_both_sides_have(tmp_path, make_run):
    root = tmp_path / "runs"
    for seed, base, abl in ((1, 700.0, 600.0), (2, 720.0, 640.0), (3, 740.0, None)):
        make_run(root, "cartpole_swingup", "ccfdm_code", seed, 100_000, {100_000: base})
        if abl is not None:
            make_run(root, "cartpole_swingup", "ccfdm_code+no_curiosity", seed, 100_000, {100_000: abl})
    make_run(root, "cartpole_swingup", "ccfdm_code+no_fdm", 1, 100_000, {100_000: 500.0})
    make_run(root, "cartpole_swingup", "curl+similarity_dot", 1, 100_000, {100_000: 400.0})
    scores, _ = scores_at_budget(load_runs([root]), 100_000)
    rows = ablation_rows(scores).set_index("ablation")
    two = rows.loc["ccfdm_code+no_curiosity"]
    assert two.seeds == "1;2" and two.base_mean == pytest.approx(710.0), "seed 3 has no ablation run"
    assert two.difference == pytest.approx(90.0), "base minus ablation"
    one = rows.loc["ccfdm_code+no_fdm"]
    assert one.difference == pytest.approx(200.0) and one.note == "n = 1 < 7 seeds: no interval"
    assert one.base_all_mean == pytest.approx(720.0) and one.base_all_sd == pytest.approx(20.0)
    assert one.base_all_n == 3 and not bool(one.within_base_sd), "200 is ten of the base's seed sds"
    assert pd.isna(two.ci_low), "two seeds a side: below the rule, no interval"
    assert rows.loc["curl+similarity_dot"].note == "no curl run"
    md = render_md(ablation_rows(scores))
    assert ("| `agent.fdm=false`, `agent.curiosity=false`; leaves out intrinsic_weight, intrinsic_decay, "
            "curiosity_error, curiosity_query, curl_weight, fdm_hidden_dim, fdm_hidden_layers, fdm_init | ccfdm_code "
            "| 1 | 500 | 700 | 720 ± 20 (n=3) | 200 | n = 1 < 7 seeds: no interval |") in md
    assert "no curl run |" in md


def test_a_difference_within_the_bases_seed_spread_says_so_and_seven_seeds_a_side_get_a_paired_interval(
        tmp_path, make_run):
    root = tmp_path / "runs"
    shift = {1: 38.0, 2: 42.0, 3: 39.0, 4: 41.0, 5: 40.0, 6: 37.0, 7: 43.0}  # the ablation's gain on each seed
    for seed in range(1, 8):
        make_run(root, "cartpole_swingup", "ccfdm_code", seed, 100_000, {100_000: 600.0 + 50 * seed})
        make_run(root, "cartpole_swingup", "ccfdm_code+similarity_dot", seed, 100_000,
                 {100_000: 600.0 + 50 * seed + shift[seed]})
    scores, _ = scores_at_budget(load_runs([root]), 100_000)
    row = ablation_rows(scores).iloc[0]
    assert row.difference == pytest.approx(-40.0) and bool(row.within_base_sd), "the base's seeds: sd 108"
    assert row.note == ""
    # paired on the seeds: the per-seed gains vary by 2, so the interval is tight, where Welch's would hold 0
    assert -43.0 < row.ci_low < -40.0 < row.ci_high < -37.0
    assert "difference within the base's seed sd (108)" in render_md(ablation_rows(scores))


def test_a_base_with_one_seed_has_no_sd_to_be_within(tmp_path, make_run):
    root = tmp_path / "runs"
    make_run(root, "cartpole_swingup", "ccfdm_code", 1, 100_000, {100_000: 700.0})
    make_run(root, "cartpole_swingup", "ccfdm_code+no_fdm", 1, 100_000, {100_000: 690.0})
    scores, _ = scores_at_budget(load_runs([root]), 100_000)
    rows = ablation_rows(scores)
    assert pd.isna(rows.iloc[0].within_base_sd) and "within the base's seed sd" not in render_md(rows)


def test_rows_whose_sides_trained_at_other_thread_counts_or_platforms_are_listed(tmp_path, make_run):
    root = tmp_path / "runs"
    amd, intel = "AuthenticAMD AVX512 torch 2.13.0+cpu", "GenuineIntel AVX512 torch 2.13.0+cpu"
    for method, seed, threads, platform in (("ccfdm_code", 1, 2, None), ("ccfdm_code", 2, 1, amd),
                                            ("ccfdm_code+no_fdm", 1, 1, amd), ("ccfdm_code+no_fdm", 2, 1, amd),
                                            ("ccfdm_code+no_curiosity", 2, None, amd),
                                            ("ccfdm_code+similarity_dot", 2, 1, intel)):
        run = make_run(root, "cartpole_swingup", method, seed, 100_000, {100_000: 500.0 + seed})
        meta = json.loads((run / "meta.json").read_text())
        extra = {"threads": threads} if threads else {}
        if platform:
            extra["segments"] = [{"commit": "a" * 40, "dirty": False, "cpu_platform": platform, "threads": threads}]
        (run / "meta.json").write_text(json.dumps({**meta, **extra}))
    runset = load_runs([root])
    scores, _ = scores_at_budget(runset, 100_000)
    rows = ablation_rows(scores, runset.runs).set_index("ablation")
    no_fdm = rows.loc["ccfdm_code+no_fdm"]
    assert no_fdm.threads_note == "ccfdm_code+no_fdm seeds 1, 2 and ccfdm_code seed 2 at 1 thread; " \
                                  "ccfdm_code seed 1 at 2 threads"
    assert no_fdm.platforms_note == f"ccfdm_code seed 1 not recorded; ccfdm_code+no_fdm seeds 1, 2 and " \
                                    f"ccfdm_code seed 2 on {amd}"
    same = rows.loc["ccfdm_code+no_curiosity"]  # seed 2 only: the same platform, its thread count unknown
    assert same.threads_note == "" and same.platforms_note == ""
    other = rows.loc["ccfdm_code+similarity_dot"]
    assert other.threads_note == "" and other.platforms_note == (f"ccfdm_code seed 2 on {amd}; "
                                                                 f"ccfdm_code+similarity_dot seed 2 on {intel}")
    md = render_md(ablation_rows(scores, runset.runs))
    assert ("- 100k / cartpole_swingup / ccfdm_code+no_fdm against ccfdm_code: threads: ccfdm_code+no_fdm seeds 1, "
            "2 and ccfdm_code seed 2 at 1 thread; ccfdm_code seed 1 at 2 threads") in md
    assert "no_curiosity against" not in md
    assert "different CPU thread counts" not in render_md(ablation_rows(scores)), "no runs given: nothing to list"

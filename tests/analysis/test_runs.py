import json

import pytest

from analysis.runs import EvalFormatError, load_runs, read_eval_csv, scores_at_budget

HEADER = "env_step,agent_step,mean_return,std_return,episode_returns,wall_time_s\n"


def reasons(runset):
    return {s.path.split("/runs/")[-1]: s.reason for s in runset.skipped}


def test_loads_fixture_runs(fixture_runs):
    runset = load_runs([fixture_runs])
    assert runset.skipped == []
    assert len(runset.runs) == 8
    assert set(runset.runs["status"]) == {"finished", "failed", "running"}
    scores, notes = scores_at_budget(runset, 100_000)
    cart = scores[(scores["task"] == "cartpole_swingup") & (scores["method"] == "ccfdm")]
    assert sorted(cart["score"]) == [700.0, 800.0, 900.0]  # the failed seed 4 is not in
    assert (scores["read_at_env_step"] == 100_000).all()
    assert any("seed_4" in n and "failed" in n for n in notes)
    # 500k walker runs give their 100k eval (final * 100k/500k).
    walker = scores[(scores["task"] == "walker_walk") & (scores["method"] == "ccfdm")]
    assert sorted(walker["score"]) == [100.0, 150.0]


def test_running_run_is_listed_with_last_step(fixture_runs):
    _, notes = scores_at_budget(load_runs([fixture_runs]), 500_000)
    assert any("curl" in n and "(running, last env_step 300000)" in n for n in notes)


@pytest.mark.parametrize("body, reason", [
    ("10000,1250,50.0,1.0,49.0;51.0,10.0\n20000,2500,60", "'std_return' empty or non-numeric at line 3"),
    ("10000,1250,50.0,1.0,49.0;51.0\n", "missing column(s): wall_time_s"),
    ("10000,1250,abc,1.0,49.0;51.0,10.0\n", "'mean_return' empty or non-numeric"),
    ("10000,1250,50.0,1.0,49.0;51.0,10.0\n10000,1250,50.0,1.0,49.0;51.0,10.0\n", "duplicate env_step"),
    ("10000,1250,50.0,1.0,9.0;11.0,10.0\n", "mean of episode_returns"),
])
def test_malformed_eval_csv_is_skipped_and_reported(tmp_path, make_run, body, reason):
    run = make_run(tmp_path / "runs", "cartpole_swingup", "ccfdm", 1, 100_000, {10_000: 50.0})
    header = HEADER if "wall_time_s" not in reason else HEADER.replace(",wall_time_s", "")
    (run / "eval.csv").write_text(header + body)
    with pytest.raises(EvalFormatError):
        read_eval_csv(run / "eval.csv")
    runset = load_runs([tmp_path / "runs"])
    assert runset.runs.empty
    (path, why), = reasons(runset).items()
    assert path.endswith("seed_1") and reason in why


def test_missing_meta_and_bad_meta_are_reported(tmp_path, make_run):
    root = tmp_path / "runs"
    orphan = make_run(root, "cartpole_swingup", "ccfdm", 1, 100_000, {100_000: 5.0})
    (orphan / "meta.json").unlink()
    bad = make_run(root, "cartpole_swingup", "ccfdm", 2, 100_000, {100_000: 5.0})
    meta = json.loads((bad / "meta.json").read_text())
    del meta["method"]
    (bad / "meta.json").write_text(json.dumps(meta))
    runset = load_runs([root])
    assert runset.runs.empty
    why = reasons(runset)
    assert why["cartpole_swingup/ccfdm/100000/seed_1"] == "eval.csv without meta.json"
    assert why["cartpole_swingup/ccfdm/100000/seed_2"] == "meta.json missing field 'method'"


def test_mixed_fingerprints_skip_the_whole_group(tmp_path, make_run):
    root = tmp_path / "runs"
    for seed, fp in ((1, "aaa"), (2, "aaa"), (3, "bbb")):
        make_run(root, "cheetah_run", "rad", seed, 100_000, {100_000: 100.0 * seed}, fingerprint=fp)
    make_run(root, "cheetah_run", "curl", 1, 100_000, {100_000: 42.0}, fingerprint="ccc")
    runset = load_runs([root])
    assert len(runset.skipped) == 3 and all("mixed config_fingerprint" in s.reason for s in runset.skipped)
    scores, _ = scores_at_budget(runset, 100_000)
    assert scores["method"].tolist() == ["curl"]


def test_one_run_per_seed_prefers_the_exact_budget(tmp_path, make_run):
    root = tmp_path / "runs"
    make_run(root, "cheetah_run", "rad", 1, 100_000, {100_000: 10.0}, fingerprint="short")
    make_run(root, "cheetah_run", "rad", 1, 500_000, {100_000: 20.0, 500_000: 50.0}, fingerprint="long")
    scores, notes = scores_at_budget(load_runs([root]), 100_000)
    assert scores["score"].tolist() == [10.0]
    assert any("same seed" in n for n in notes)
    scores, _ = scores_at_budget(load_runs([root]), 500_000)
    assert scores["score"].tolist() == [50.0]


def test_finished_run_without_eval_at_budget_is_noted(tmp_path, make_run):
    root = tmp_path / "runs"
    make_run(root, "cheetah_run", "rad", 1, 500_000, {490_000: 10.0})
    scores, notes = scores_at_budget(load_runs([root]), 500_000)
    assert scores.empty
    assert any("no eval at exactly env_step 500000; last env_step 490000" in n for n in notes)


def test_runs_are_grouped_by_the_label_their_config_earns_not_by_a_default_that_moved(tmp_path, make_run):
    """Two seeds of `ccfdm+batch_size_128`: one trained when `merged` was ccfdm's default, one under
    Algorithm 1's order. They are never averaged: the first is relabelled by its config, and a config no
    ablation explains is refused, naming the field."""
    from omegaconf import OmegaConf

    from ccfdm.harness.hydra_config import compose

    root = tmp_path / "runs"
    composed = compose(["agent=ccfdm", "agent.batch_size=128", "ablation=batch_size_128", "run_dir=_"])
    for seed, schedule, hidden in ((1, "merged", 1024), (2, "aux_first", 1024), (3, "aux_first", 64)):
        run = make_run(root, "cartpole_swingup", "ccfdm+batch_size_128", seed, 100_000, {100_000: 100.0 * seed},
                       fingerprint=f"fp-{schedule}-{hidden}")
        meta = json.loads((run / "meta.json").read_text())
        (run / "meta.json").write_text(json.dumps({**meta, "agent": "ccfdm", "ablation": "batch_size_128"}))
        cfg = OmegaConf.to_container(composed, resolve=True)
        cfg["agent"].update(update_schedule=schedule, hidden_dim=hidden)
        (run / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    runset = load_runs([root])
    scores, _ = scores_at_budget(runset, 100_000)
    assert dict(zip(scores["seed"], scores["method"])) == {
        1: "ccfdm+batch_size_128+schedule_merged", 2: "ccfdm+batch_size_128"}
    [refused] = runset.skipped
    assert refused.path.endswith("seed_3") and "agent.hidden_dim (64, preset 1024)" in refused.reason

import pandas as pd
import pytest

from analysis.external import default_files, external_scores_at_budget, load_external

SHIPPED = ["cartpole_swingup", "cheetah_run", "reacher_easy", "walker_walk"]


@pytest.fixture
def shipped(repo):
    files = default_files(repo / "results" / "reference")
    assert [f.name for f in files] == [f"dmc_{t}.csv" for t in SHIPPED]
    return files


@pytest.mark.parametrize("budget", [100_000, 500_000])
def test_shipped_drqv2_numbers(shipped, budget):
    curves = load_external(shipped)
    got = external_scores_at_budget(curves, budget)
    for path in shipped:
        raw = pd.read_csv(path)
        # The shipped curves evaluate every 20k frames, so each budget is hit exactly by every seed.
        assert (raw["frame"] % 20_000 == 0).all()
        at = raw[raw["frame"] == budget]
        assert at["seed"].nunique() == raw["seed"].nunique() == 10
        task = raw["task"].iloc[0]
        mine = got[got["task"] == task]
        assert len(mine) == 10 and set(mine["method"]) == {"DrQ-v2"}
        assert (mine["read_at_env_step"] == budget).all()
        assert mine["score"].mean() == pytest.approx(at["episode_reward"].mean())
        assert mine["score"].std(ddof=1) == pytest.approx(at["episode_reward"].std(ddof=1))


def test_known_value_cheetah_100k(shipped):
    got = external_scores_at_budget(load_external(shipped), 100_000)
    cheetah = got[got["task"] == "cheetah_run"]["score"]
    assert cheetah.mean() == pytest.approx(273.193, abs=1e-3)
    assert len(cheetah) == 10


def test_last_eval_at_or_before_and_alias(tmp_path):
    path = tmp_path / "dmc_cup_catch.csv"
    pd.DataFrame({
        "agent": "X", "task": "cup_catch", "seed": [1, 1, 1, 2, 2], "frame": [0, 90_000, 110_000, 0, 60_000],
        "episode_reward": [0.0, 500.0, 600.0, 0.0, 300.0], "hour": 0.0,
    }).to_csv(path)
    got = external_scores_at_budget(load_external([path]), 100_000)
    # seed 1 read at 90k; seed 2's curve ends at 60k < 100k, so it is left out.
    assert got[["task", "seed", "read_at_env_step", "score"]].values.tolist() == [
        ["ball_in_cup_catch", 1, 90_000, 500.0]]


def test_missing_column_is_named(tmp_path):
    path = tmp_path / "bad.csv"
    pd.DataFrame({"agent": ["X"], "task": ["t"], "seed": [1], "step": [0], "episode_reward": [1.0]}).to_csv(path)
    with pytest.raises(ValueError, match="missing column.*frame"):
        load_external([path])


def test_the_drqv2_protocol_is_stated_per_task_from_the_agent_config(monkeypatch):
    from analysis import external

    text = external.protocol_of(external.DRQV2)
    assert "DDPG with 3-step returns at batch 256 (walker_walk: 1-step returns at batch 512)" in text
    assert text.startswith("another protocol: action repeat 2 on every task") and "(24k updates per 100k" in text
    # The text is read from the config's by_task mappings, so a task the config sets apart is named in it.
    composed = external.preset_agent
    monkeypatch.setattr(external, "preset_agent", lambda agent, ablation, task: {
        **composed(agent, ablation, task), **({"nstep": 5} if task == "cheetah_run" else {})})
    external.drqv2_protocol.cache_clear()
    try:
        assert ("3-step returns at batch 256 (cheetah_run: 5-step returns at batch 256; walker_walk: 1-step returns "
                "at batch 512)") in external.protocol_of(external.DRQV2)
    finally:
        external.drqv2_protocol.cache_clear()

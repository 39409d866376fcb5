"""An agent on a protocol of its own (drqv2: DrQ-v2's) gets no Table 1 column: its runs sit beside the published
curves of that protocol, named as ours."""

import pandas as pd

from analysis import DEFAULT_METHODS, OWN_PROTOCOL_AGENTS
from analysis.table import main


def test_drqv2_runs_sit_beside_the_published_curves_not_in_table_1(tmp_path, fixture_runs, make_run, eval_grid):
    assert OWN_PROTOCOL_AGENTS == ("drqv2",) and "drqv2" not in DEFAULT_METHODS
    for seed in (1, 2):
        make_run(fixture_runs, "cartpole_swingup", "drqv2", seed, 100_000, eval_grid(850.0, 100_000), action_repeat=2)
    out = tmp_path / "out"
    assert main(["--runs", str(fixture_runs), "--out", str(out)]) == 0
    csv = pd.read_csv(out / "table.csv")
    assert "drqv2" not in set(csv["column"]), "no column of this suite's protocol holds drqv2"
    ours = csv[(csv["column"] == "drqv2 (ours)") & (csv["task"] == "cartpole_swingup") & (csv["env_steps"] == 100_000)]
    assert len(ours) == 1 and ours.iloc[0]["mean"] == 850.0 and ours.iloc[0]["n_seeds"] == 2
    md = (out / "table.md").read_text()
    assert "this suite's drqv2 runs, on DrQ-v2's protocol" in md


def test_each_drqv2_seed_is_placed_among_the_published_seeds(tmp_path, fixture_runs, make_run, eval_grid):
    # The shipped DrQ-v2 cartpole_swingup seeds at 100k run from 168.3 to 824.4, three of them below 700.
    for seed, final in zip((1, 2, 3), (700.0, 850.0, 100.0)):
        make_run(fixture_runs, "cartpole_swingup", "drqv2", seed, 100_000, eval_grid(final, 100_000),
                 action_repeat=2)
    out = tmp_path / "out"
    assert main(["--runs", str(fixture_runs), "--out", str(out)]) == 0
    checks = pd.read_csv(out / "table_published.csv")
    assert list(checks["seed"]) == [1, 2, 3] and set(checks["published"]) == {"DrQ-v2"}
    assert (checks["n_published"] == 10).all() and (checks["env_steps"] == 100_000).all()
    assert list(checks["placement"]) == ["within", "above", "below"]
    assert list(checks["published_below"]) == [3, 10, 0]
    assert round(checks["published_mean"].iloc[0]) == 626 and round(checks["published_std"].iloc[0]) == 268
    md = (out / "table.md").read_text()
    assert ("- 100k, cartpole_swingup: drqv2 (ours) seed 1: 700, within the range of the 10 published DrQ-v2 seeds "
            "(168 to 824; mean 626 ± 268); 3 of them score below it") in md
    assert "seed 2: 850, above the range" in md and "seed 3: 100, below the range" in md
    assert "No finished `drqv2` run" not in md


def test_without_a_drqv2_run_the_check_says_so(tmp_path, fixture_runs):
    out = tmp_path / "out"
    assert main(["--runs", str(fixture_runs), "--out", str(out)]) == 0
    assert pd.read_csv(out / "table_published.csv").empty
    assert "- No finished `drqv2` run at a budget of a task with published DrQ-v2 curves yet." in (
        out / "table.md").read_text()


def test_the_curves_name_drqv2_as_ours_and_say_where_it_falls(tmp_path, fixture_runs, make_run, eval_grid,
                                                              monkeypatch):
    import matplotlib.pyplot as plt

    from analysis import curves

    drawn = {}

    def record(fig, out_dir, name, formats):
        drawn[name] = ([ln.get_label() for ax in fig.axes for ln in ax.lines],
                       [t.get_text() for ax in fig.axes for t in ax.texts])
        plt.close(fig)
        return []

    monkeypatch.setattr(curves, "_save", record)
    make_run(fixture_runs, "cartpole_swingup", "drqv2", 1, 100_000, eval_grid(700.0, 100_000), action_repeat=2)
    assert curves.main(["--runs", str(fixture_runs), "--out", str(tmp_path / "out")]) == 0
    lines, texts = drawn["curves_cartpole_swingup"]
    assert "drqv2 (ours) (n=1, one seed)" in lines and any(lab.startswith("DrQ-v2 (n=10") for lab in lines)
    placed = [t for t in texts if "published DrQ-v2 seeds" in t]
    assert len(placed) == 1 and " ".join(placed[0].split()).startswith("100k: drqv2 (ours) seed 1: 700, within")
    assert not any("published DrQ-v2 seeds" in t for t in drawn["curves_walker_walk"][1])

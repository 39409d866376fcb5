"""An agent on a protocol of its own (drqv2: DrQ-v2's) gets no Table 1 column: its runs sit beside the published
curves of that protocol, named as ours."""

import pandas as pd

from analysis import DEFAULT_METHODS, OWN_PROTOCOL_AGENTS
from analysis.table import main

# The labels name the protocol: neither reads as a column of this suite's protocol.
OURS = "drqv2 (ours, DrQ-v2's protocol: action repeat 2, DDPG)"
PUBLISHED = "DrQ-v2 (published, DrQ-v2's protocol: action repeat 2, DDPG)"


def test_drqv2_runs_sit_beside_the_published_curves_not_in_table_1(tmp_path, fixture_runs, make_run, eval_grid):
    assert OWN_PROTOCOL_AGENTS == ("drqv2",) and "drqv2" not in DEFAULT_METHODS
    for seed in (1, 2):
        make_run(fixture_runs, "cartpole_swingup", "drqv2", seed, 100_000, eval_grid(850.0, 100_000), action_repeat=2)
    out = tmp_path / "out"
    assert main(["--runs", str(fixture_runs), "--out", str(out)]) == 0
    csv = pd.read_csv(out / "table.csv")
    assert "drqv2" not in set(csv["column"]), "no column of this suite's protocol holds drqv2"
    ours = csv[(csv["column"] == OURS) & (csv["task"] == "cartpole_swingup") & (csv["env_steps"] == 100_000)]
    assert len(ours) == 1 and ours.iloc[0]["mean"] == 850.0 and ours.iloc[0]["n_seeds"] == 2
    assert PUBLISHED in set(csv["column"])
    assert all("DrQ-v2's protocol: action repeat 2, DDPG" in c for c in set(csv["column"]) if "drqv2" in c.lower())
    md = (out / "table.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| Env steps | Task |"))
    assert f"| {OURS} |" in header and f"| {PUBLISHED} |" in header
    assert "this suite's drqv2 runs, on DrQ-v2's protocol: action repeat 2 on every task" in md
    tex_header = next(line for line in (out / "table.tex").read_text().splitlines()
                      if line.startswith("Env steps & Task & ccfdm"))
    assert f" & {PUBLISHED} & {OURS} \\\\" in tex_header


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
    assert (f"- 100k, cartpole_swingup: {OURS} seed 1: 700, within the range of the 10 published DrQ-v2 seeds "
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
    assert f"{OURS} (n=1, one seed)" in lines and any(lab.startswith(f"{PUBLISHED} (n=10") for lab in lines)
    placed = [t for t in (" ".join(t.split()) for t in texts) if "published DrQ-v2 seeds" in t]  # wrapped lines joined
    assert len(placed) == 1 and placed[0].startswith(f"100k: {OURS} seed 1: 700, within")
    assert not any("published DrQ-v2 seeds" in " ".join(t.split()) for t in drawn["curves_walker_walk"][1])


SMALLER = "drqv2 (ours, DrQ-v2's protocol: action repeat 2, DDPG; replay 100k slots, not DrQ-v2's 1M)"


def drqv2_run(root, make_run, eval_grid, seed, env_steps, final, replay_capacity=100_000):
    """A drqv2 run whose config.yaml records what its replay held: env_steps, action_repeat, train.replay_capacity."""
    run = make_run(root, "cartpole_swingup", "drqv2", seed, env_steps, eval_grid(final, env_steps), action_repeat=2)
    (run / "config.yaml").write_text(f"task: cartpole_swingup\nseed: {seed}\nenv_steps: {env_steps}\naction_repeat: 2\n"
                                     f"train:\n  replay_capacity: {replay_capacity}\n")
    return run


def test_a_drqv2_run_that_outgrew_its_replay_is_labelled_so(tmp_path, fixture_runs, make_run, eval_grid, monkeypatch):
    # Seed 1 writes 50,000 agent steps + 100 episode-start frames into its 100k slots: it keeps every frame, as
    # DrQ-v2's 1M replay does. Seed 2 writes 250,000 + 500 by 500k: its replay overwrote frames DrQ-v2's keeps.
    drqv2_run(fixture_runs, make_run, eval_grid, 1, 100_000, 700.0)
    drqv2_run(fixture_runs, make_run, eval_grid, 2, 500_000, 800.0)
    out = tmp_path / "out"
    assert main(["--runs", str(fixture_runs), "--out", str(out)]) == 0
    csv = pd.read_csv(out / "table.csv")
    cells = csv[(csv["task"] == "cartpole_swingup") & csv["column"].isin([OURS, SMALLER])].set_index(
        ["column", "env_steps"])["mean"]
    assert cells[(OURS, 100_000)] == 700.0 and pd.isna(cells[(OURS, 500_000)])
    assert cells[(SMALLER, 100_000)] == 160.0 and cells[(SMALLER, 500_000)] == 800.0  # the run's 100k eval too
    checks = pd.read_csv(out / "table_published.csv")
    assert list(zip(checks["env_steps"], checks["label"], checks["seed"])) == [
        (100_000, OURS, 1), (100_000, SMALLER, 2), (500_000, SMALLER, 2)]
    md = (out / "table.md").read_text()
    assert f"- 500k, cartpole_swingup: {SMALLER} seed 2: 800, " in md
    assert ("this suite's drqv2 runs, on DrQ-v2's protocol but with a smaller replay (replay 100k slots, not "
            "DrQ-v2's 1M: the run overwrote frames that DrQ-v2's replay keeps)") in md

    import matplotlib.pyplot as plt

    from analysis import curves

    legends = {}

    def record(fig, out_dir, name, formats):
        legends[name] = [ln.get_label() for ax in fig.axes for ln in ax.lines]
        plt.close(fig)
        return []

    monkeypatch.setattr(curves, "_save", record)
    assert curves.main(["--runs", str(fixture_runs), "--out", str(tmp_path / "figures")]) == 0
    assert {f"{OURS} (n=1, one seed)", f"{SMALLER} (n=1, one seed)"} <= set(legends["curves_cartpole_swingup"])


def test_the_replay_label_counts_each_episode_s_first_frame(tmp_path, make_run, eval_grid):
    # At action repeat 2 a 100k-slot replay holds 199,600 env steps (99,800 agent steps + 200 episode starts) and no
    # more; a replay as large as DrQ-v2's, or larger, is never smaller than it.
    from analysis.collect import own_protocol_runs
    from analysis.runs import load_runs

    root = tmp_path / "runs"
    for seed, env_steps, capacity in ((1, 199_600, 100_000), (2, 200_000, 100_000), (3, 2_500_000, 1_000_000)):
        drqv2_run(root, make_run, eval_grid, seed, env_steps, 500.0, replay_capacity=capacity)
    make_run(root, "cartpole_swingup", "drqv2", 4, 500_000, eval_grid(500.0, 500_000), action_repeat=2)  # no replay
    own = own_protocol_runs(load_runs([root]).runs)
    label_of_seed = {int(path.rpartition("seed_")[2]): label for path, label in zip(own["path"], own["label"])}
    assert label_of_seed == {1: OURS, 2: SMALLER, 3: OURS, 4: OURS}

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

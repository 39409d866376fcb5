"""The generalization table: mean ± sample std over seeds per setting (n/a for one seed), the ratio to clean,
and a plain 'no results'."""

import pandas as pd

from analysis.generalization import report


def write_generalization(run_dir, rows):
    lines = ["setting,episodes,mean_return,std_return,episode_returns,checkpoint_env_step,suite_version"]
    lines += [f"{s},2,{m},1.0,{m - 1};{m + 1},100000,1" for s, m in rows]
    (run_dir / "generalization.csv").write_text("\n".join(lines) + "\n")


def test_table_means_over_seeds_and_ratio_to_clean(tmp_path, make_run, eval_grid):
    root = tmp_path / "runs"
    for seed, (clean, hard) in {1: (800.0, 400.0), 2: (600.0, 200.0)}.items():
        run = make_run(root, "cartpole_swingup", "curl", seed, 100_000, eval_grid(700, 100_000))
        write_generalization(run, [("clean", clean), ("color_hard", hard)])
    run = make_run(root, "cartpole_swingup", "rad", 1, 100_000, eval_grid(700, 100_000))
    write_generalization(run, [("clean", 500.0), ("color_hard", 500.0)])
    md_path, csv_path, png = report([root], tmp_path, tmp_path / "figures")
    table = pd.read_csv(csv_path)
    curl_hard = table[(table.method == "curl") & (table.setting == "color_hard")].iloc[0]
    assert curl_hard["mean"] == 300.0 and abs(curl_hard["std"] - 141.4214) < 1e-3 and curl_hard["n_seeds"] == 2
    assert abs(curl_hard["ratio_to_clean"] - 300.0 / 700.0) < 1e-4
    md = md_path.read_text()
    assert "| curl | 2 | 100000 | 700.0 ± 141.4 (1.00) | 300.0 ± 141.4 (0.43) |" in md
    assert "| rad | 1 | 100000 | 500.0 ± n/a (1.00) | 500.0 ± n/a (1.00) |" in md
    assert "not DMControl-GB's" in md and png.stat().st_size > 0


def test_no_results_says_how_to_make_them(tmp_path, make_run, eval_grid):
    root = tmp_path / "runs"
    make_run(root, "cartpole_swingup", "curl", 1, 100_000, eval_grid(700, 100_000))
    md_path, csv_path, _ = report([root], tmp_path, tmp_path / "figures")
    assert "No run has generalization results yet" in md_path.read_text() and "make generalize" in md_path.read_text()
    assert pd.read_csv(csv_path).empty

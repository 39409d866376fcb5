"""The generalization page: one statistic (the mean over seeds of each run's ratio to its own clean return), the
fresh clean return beside Table 1's, the comparison at the same clean return, and a plain 'no results'."""

import numpy as np
import pandas as pd
import pytest

from analysis.generalization import (
    EVAL_ROW,
    ancova,
    load,
    per_run_scores,
    rank_correlation,
    report,
    run_score,
    summarise,
)


def write_generalization(run_dir, rows, episodes=2):
    lines = ["setting,episodes,mean_return,std_return,episode_returns,checkpoint_env_step,suite_version"]
    lines += [f"{s},{episodes},{m},1.0,{m - 1};{m + 1},100000,1" for s, m in rows]
    (run_dir / "generalization.csv").write_text("\n".join(lines) + "\n")


def test_table_means_over_seeds_and_mean_of_the_runs_ratios(tmp_path, make_run, eval_grid):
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
    # the mean of the runs' ratios (400/800 + 200/600) / 2, not the ratio of the means 300/700
    assert abs(curl_hard["mean_ratio_to_clean"] - (0.5 + 1 / 3) / 2) < 1e-4
    md = md_path.read_text()
    assert "| curl | 2 | 100000 | 700.0 ± 0.0 | 700.0 ± 141.4 | 300.0 ± 141.4 (0.42) | 0.42 ± 0.12 |" in md
    assert "| rad | 1 | 100000 | 700.0 ± n/a | 500.0 ± n/a | 500.0 ± n/a (1.00) | 1.00 ± n/a |" in md
    assert "clean (fresh evaluation: the generalization tool's own 2 episodes)" in md
    assert "not DMControl-GB's" in md and png.stat().st_size > 0


def test_per_run_score_is_the_mean_of_the_runs_own_ratios(tmp_path, make_run, eval_grid):
    root = tmp_path / "runs"
    run = make_run(root, "cartpole_swingup", "curl", 1, 100_000, eval_grid(650, 100_000))
    write_generalization(run, [("clean", 400.0), ("color_hard", 100.0), ("light", 300.0), ("camera_easy", 440.0)])
    run = make_run(root, "cartpole_swingup", "curl", 2, 100_000, eval_grid(700, 100_000))
    write_generalization(run, [("clean", 0.0), ("color_hard", 100.0)])  # no clean return to divide by: no score
    scores = per_run_scores(load([root])[0])
    assert list(scores.columns[:6]) == ["task", "method", "seed", "env_steps", "clean", "score"]
    (row,) = scores.itertuples()
    assert (row.task, row.method, row.seed, row.env_steps, row.clean) == ("cartpole_swingup", "curl", 1, 100_000,
                                                                         400.0)
    assert row.score == pytest.approx((100 / 400 + 300 / 400 + 440 / 400) / 3)
    assert run_score([100.0, 300.0, 440.0], 400.0) == pytest.approx(0.7)


def test_clean_is_named_a_fresh_evaluation_beside_table_1s_return(tmp_path, make_run, eval_grid):
    root = tmp_path / "runs"
    run = make_run(root, "cartpole_swingup", "ccfdm_code", 2, 100_000, eval_grid(427.4, 100_000))
    write_generalization(run, [("clean", 367.7), ("color_hard", 110.0)], episodes=10)
    per_run, _ = load([root])
    scores = per_run_scores(per_run)
    assert scores["eval_return"].iloc[0] == pytest.approx(427.4) and scores["clean"].iloc[0] == pytest.approx(367.7)
    summary = summarise(per_run)
    assert summary[summary.setting == EVAL_ROW]["mean"].iloc[0] == pytest.approx(427.4)
    md = report([root], tmp_path, tmp_path / "figures")[0].read_text()
    assert "| ccfdm_code | 2 | 100000 | 427.4 | 367.7 | 0.299 |" in md  # the run: Table 1's beside the fresh one
    assert "Table 1's return (eval.csv)" in md and "fresh evaluation: the generalization tool's own 10 episodes" in md


def test_no_eval_at_the_checkpoint_step_is_said_not_invented(tmp_path, make_run):
    root = tmp_path / "runs"
    run = make_run(root, "cartpole_swingup", "curl", 1, 100_000, {50_000: 300.0})
    write_generalization(run, [("clean", 400.0), ("color_hard", 100.0)])
    per_run, skipped = load([root])
    assert not skipped and per_run["eval_return"].isna().all()
    assert "no eval at the step" in report([root], tmp_path, tmp_path / "figures")[0].read_text()


def test_ancova_recovers_an_exact_linear_relation_and_the_method_effects():
    clean = np.array([300.0, 500.0, 700.0, 400.0, 600.0, 800.0, 550.0])
    methods = np.array(["a", "a", "a", "b", "b", "b", "c"])
    effect = {"a": 0.9, "b": 0.8, "c": 0.7}
    score = np.array([effect[m] for m in methods]) - 0.0005 * clean
    fit = ancova(clean, score, methods)
    center = clean.mean()
    assert fit["identified"] and fit["center"] == pytest.approx(center) and fit["b"] == pytest.approx(-0.0005)
    for m, e in effect.items():  # each method's score read at the mean clean return
        assert fit["adjusted"][m] == pytest.approx(e - 0.0005 * center)
    assert fit["df"] == 3 and fit["adjusted_se"]["a"] == pytest.approx(0.0, abs=1e-9)  # an exact fit


def test_ancova_with_noise_gives_the_textbook_standard_errors():
    rng = np.random.default_rng(0)
    clean = rng.uniform(200, 800, 16)
    methods = np.array(["a"] * 8 + ["b"] * 8)
    score = np.where(methods == "a", 0.9, 0.7) - 0.0004 * clean + rng.normal(0, 0.02, 16)
    fit = ancova(clean, score, methods)
    design = np.column_stack([methods == "a", methods == "b", clean - clean.mean()]).astype(float)
    coef, rss = np.linalg.lstsq(design, score, rcond=None)[:2]
    se = np.sqrt(np.diag(rss[0] / 13 * np.linalg.inv(design.T @ design)))
    assert fit["b"] == pytest.approx(coef[2]) and fit["b_se"] == pytest.approx(se[2])
    assert fit["adjusted_se"]["b"] == pytest.approx(se[1]) and fit["df"] == 13


def test_ancova_without_two_runs_of_one_method_determines_no_slope():
    fit = ancova([300.0, 500.0], [0.7, 0.6], ["a", "b"])
    assert not fit["identified"] and np.isnan(fit["b"]) and np.isnan(fit["adjusted"]["a"])


def test_rank_correlation_of_score_with_clean():
    assert rank_correlation([338, 441, 782, 368], [0.667, 0.635, 0.493, 0.661]) == pytest.approx(-1.0)
    assert np.isnan(rank_correlation([300, 400], [0.5, 0.4]))


def _falling_with_clean(tmp_path, make_run, eval_grid, seeds: int):
    """curl and rad with `seeds` seeds each; every run's score 1.1 - clean / 1000 (curl) or 0.1 higher (rad)."""
    root = tmp_path / "runs"
    for method, shift, base in (("curl", 0.0, 300.0), ("rad", 0.1, 520.0)):
        for seed in range(1, seeds + 1):
            clean = base + 50.0 * seed
            run = make_run(root, "cartpole_swingup", method, seed, 100_000, eval_grid(clean, 100_000))
            write_generalization(run, [("clean", clean), ("color_hard", clean * (1.1 + shift - clean / 1000))])
    return report([root], tmp_path, tmp_path / "figures")[0].read_text()


def test_page_compares_at_the_same_clean_return_without_intervals_below_min_seeds(tmp_path, make_run, eval_grid):
    md = _falling_with_clean(tmp_path, make_run, eval_grid, seeds=3)
    # clean 350, 400, 450 (curl) and 570, 620, 670 (rad): mean 510; b = -1 per 1000, so -0.100 per 100; read at
    # 510, curl scores 1.1 - 0.51 and rad 1.2 - 0.51, where their own runs' means are 0.70 and 0.58
    assert "Pooled slope b = -0.100 score per 100 of clean return (n = 3 vs 3 < 7 seeds: no interval" in md
    assert "Spearman's rank correlation of the runs' scores with their clean returns, all methods: -1.00" in md
    assert "| curl | 3 | 400.0 (350-450) | 0.70 | 0.59 | -0.11 | n = 3 < 7 seeds: no interval |" in md
    assert "| rad | 3 | 620.0 (570-670) | 0.58 | 0.69 | 0.11 | n = 3 < 7 seeds: no interval |" in md
    assert "The clean returns of curl, rad lie outside every other method's" in md
    assert "it lies outside the clean returns of the runs of curl, rad" in md


def test_page_shows_intervals_from_min_seeds(tmp_path, make_run, eval_grid):
    md = _falling_with_clean(tmp_path, make_run, eval_grid, seeds=7)
    # clean 350-650 (curl) and 570-870 (rad): mean 610; an exact fit, so a zero-width interval
    assert "| curl | 7 | 500.0 (350-650) | 0.60 | 0.49 | -0.11 | [0.49, 0.49] |" in md
    assert "lie outside every other method's" not in md
    assert "95% interval [-0.100, -0.100]" in md


def test_no_results_says_how_to_make_them(tmp_path, make_run, eval_grid):
    root = tmp_path / "runs"
    make_run(root, "cartpole_swingup", "curl", 1, 100_000, eval_grid(700, 100_000))
    md_path, csv_path, _ = report([root], tmp_path, tmp_path / "figures")
    assert "No run has generalization results yet" in md_path.read_text() and "make generalize" in md_path.read_text()
    assert pd.read_csv(csv_path).empty


def _two_methods(tmp_path, make_run, eval_grid):
    """curl: two seeds; rad and an ablation of ccfdm_code: one seed each."""
    root = tmp_path / "runs"
    for seed, (clean, hard) in {1: (800.0, 400.0), 2: (600.0, 200.0)}.items():
        run = make_run(root, "cartpole_swingup", "curl", seed, 100_000, eval_grid(700, 100_000))
        write_generalization(run, [("clean", clean), ("color_hard", hard)])
    for method in ("rad", "ccfdm_code+no_fdm"):
        run = make_run(root, "cartpole_swingup", method, 1, 100_000, eval_grid(700, 100_000))
        write_generalization(run, [("clean", 500.0), ("color_hard", 150.0)])
    per_run, _ = load([root])
    return summarise(per_run), per_run


def test_figure_has_absolute_ratio_and_score_panels_and_no_error_bars(tmp_path, make_run, eval_grid):
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.container import BarContainer, ErrorbarContainer

    from analysis.generalization import figure

    summary, per_run = _two_methods(tmp_path, make_run, eval_grid)
    fig = figure(summary, per_run)
    absolute, ratio, against_clean = fig.axes
    assert absolute.get_xlabel() == "episode return" and "clean" in ratio.get_xlabel()
    assert "clean return" in against_clean.get_xlabel() and "score" in against_clean.get_ylabel()
    for ax in (absolute, ratio):  # no error bar, no cap, not even a zero-height one at n = 1
        assert not any(isinstance(c, ErrorbarContainer) for c in ax.containers)
        assert not any(isinstance(c, LineCollection) for c in ax.collections)
    widths = {ax: sorted(round(p.get_width(), 4) for c in ax.containers if isinstance(c, BarContainer)
                         for p in c.patches) for ax in (absolute, ratio)}
    assert widths[absolute] == [150.0, 150.0, 300.0, 500.0, 500.0, 700.0]  # the means; eval.csv's is not a bar
    # color_hard: the mean of the runs' own ratios (curl: (0.5 + 1/3) / 2); the clean bar (1) is left out
    assert widths[ratio] == [0.3, 0.3, round((0.5 + 1 / 3) / 2, 4)]
    seeds = [ln for ln in absolute.lines if ln.get_label() == "_seed"]
    assert sorted(x for ln in seeds for x in ln.get_xdata()) == [200.0, 400.0, 600.0, 800.0]  # curl's 2 seeds only
    labels = [t.get_text() for t in absolute.get_yticklabels()]
    assert labels == ["curl (n=2)", "rad (n=1)", "ccfdm_code+no_fdm (n=1)"]  # plain methods, then ablations
    points = sorted((x, round(y, 4)) for ln in against_clean.lines if not ln.get_label().startswith("_")
                    for x, y in zip(ln.get_xdata(), ln.get_ydata()))
    assert points == [(500.0, 0.3), (500.0, 0.3), (600.0, round(1 / 3, 4)), (800.0, 0.5)]  # one dot per run
    plt.close(fig)


def test_figure_reads_on_a_page_labels_apart_and_legend_off_the_bars(tmp_path, make_run, eval_grid):
    import matplotlib.pyplot as plt
    from PIL import Image

    from analysis.generalization import figure, plot

    summary, per_run = _two_methods(tmp_path, make_run, eval_grid)
    png = plot(summary, tmp_path / "figures" / "generalization.png", per_run)
    width, _ = Image.open(png).size
    assert 1500 <= width <= 2100, width
    fig = figure(summary, per_run)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ticks = [t.get_window_extent(renderer) for t in fig.axes[0].get_yticklabels()]
    assert all(not a.overlaps(b) for i, a in enumerate(ticks) for b in ticks[:i])
    titles = [ax.title.get_window_extent(renderer) for ax in fig.axes]
    assert all(not a.overlaps(b) for i, a in enumerate(titles) for b in titles[:i])
    (legend,) = fig.legends
    box = legend.get_window_extent(renderer)
    assert all(not box.overlaps(ax.get_window_extent(renderer)) for ax in fig.axes)
    plt.close(fig)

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


def _two_methods(tmp_path, make_run, eval_grid):
    """curl: two seeds; rad and an ablation of ccfdm_code: one seed each."""
    from analysis.generalization import load, summarise

    root = tmp_path / "runs"
    for seed, (clean, hard) in {1: (800.0, 400.0), 2: (600.0, 200.0)}.items():
        run = make_run(root, "cartpole_swingup", "curl", seed, 100_000, eval_grid(700, 100_000))
        write_generalization(run, [("clean", clean), ("color_hard", hard)])
    for method in ("rad", "ccfdm_code+no_fdm"):
        run = make_run(root, "cartpole_swingup", method, 1, 100_000, eval_grid(700, 100_000))
        write_generalization(run, [("clean", 500.0), ("color_hard", 150.0)])
    per_run, _ = load([root])
    return summarise(per_run), per_run


def test_figure_has_absolute_and_ratio_panels_and_no_error_bars(tmp_path, make_run, eval_grid):
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.container import BarContainer, ErrorbarContainer

    from analysis.generalization import figure

    summary, per_run = _two_methods(tmp_path, make_run, eval_grid)
    fig = figure(summary, per_run)
    absolute, ratio = fig.axes
    assert absolute.get_xlabel() == "episode return" and "clean" in ratio.get_xlabel()
    for ax in (absolute, ratio):  # no error bar, no cap, not even a zero-height one at n = 1
        assert not any(isinstance(c, ErrorbarContainer) for c in ax.containers)
        assert not any(isinstance(c, LineCollection) for c in ax.collections)
    widths = {ax: sorted(round(p.get_width(), 4) for c in ax.containers if isinstance(c, BarContainer)
                         for p in c.patches) for ax in (absolute, ratio)}
    assert widths[absolute] == [150.0, 150.0, 300.0, 500.0, 500.0, 700.0]  # the means
    assert widths[ratio] == [0.3, 0.3, round(300 / 700, 4)]  # color_hard / clean; the clean bar (1) is left out
    seeds = [ln for ln in absolute.lines if ln.get_label() == "_seed"]
    assert sorted(x for ln in seeds for x in ln.get_xdata()) == [200.0, 400.0, 600.0, 800.0]  # curl's 2 seeds only
    labels = [t.get_text() for t in absolute.get_yticklabels()]
    assert labels == ["curl (n=2)", "rad (n=1)", "ccfdm_code+no_fdm (n=1)"]  # plain methods, then ablations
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
    (legend,) = fig.legends
    box = legend.get_window_extent(renderer)
    assert all(not box.overlaps(ax.get_window_extent(renderer)) for ax in fig.axes)
    plt.close(fig)

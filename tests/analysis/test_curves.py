from analysis import TASKS
from analysis.curves import main


def test_curves_without_runs(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out"
    assert main(["--runs", str(empty), "--out", str(out), "--format", "png"]) == 0
    assert (out / "figures" / "fig3_mean_score.png").is_file()
    assert (out / "figures" / "curves_cheetah_run.png").is_file()


def test_each_task_figure_has_the_first_100k_beside_the_whole_axis(tmp_path, fixture_runs, monkeypatch):
    import matplotlib.pyplot as plt

    from analysis import curves

    right_ends = {}

    def record(fig, out_dir, name, formats):
        right_ends[name] = [ax.get_xlim()[1] for ax in fig.axes if ax.axison]  # not the legends' cells
        plt.close(fig)
        return []

    monkeypatch.setattr(curves, "_save", record)
    assert main(["--runs", str(fixture_runs), "--out", str(tmp_path / "a")]) == 0
    assert right_ends["curves_cartpole_swingup"] == [100_000 * 1.03, 500_000 * 1.03]
    assert main(["--runs", str(fixture_runs), "--out", str(tmp_path / "b"), "--max-env-step", "100000"]) == 0
    assert right_ends["curves_cartpole_swingup"] == [100_000 * 1.03]  # no second panel of the same span


def test_curves_write_png_and_pdf_byte_reproducibly(tmp_path, fixture_runs):
    import time

    first, second = tmp_path / "a", tmp_path / "b"
    assert main(["--runs", str(fixture_runs), "--out", str(first)]) == 0
    names = [f"curves_{t}" for t in TASKS] + ["curves_all", "fig3_mean_score"]
    assert sorted(p.name for p in (first / "figures").iterdir()) == sorted(f"{n}.{e}" for n in names
                                                                          for e in ("png", "pdf"))
    assert all(p.stat().st_size > 1000 for p in (first / "figures").iterdir())
    time.sleep(1.1)  # a creation date would differ now
    assert main(["--runs", str(fixture_runs), "--out", str(second)]) == 0
    for path in sorted((first / "figures").iterdir()):
        assert path.read_bytes() == (second / "figures" / path.name).read_bytes(), path.name


def test_six_task_mean_only_for_methods_with_six_tasks_and_empty_panels_say_so():
    import matplotlib.pyplot as plt
    import pandas as pd

    from analysis import BUDGETS
    from analysis.curves import plot_fig3, plot_task

    rows = [{"column": "curl", "task": t, "env_steps": b, "score": 500.0} for t in TASKS for b in BUDGETS]
    rows += [{"column": "sac_state", "task": "cartpole_swingup", "env_steps": 100_000, "score": 850.0}]
    paper = pd.DataFrame(columns=["task", "method", "env_steps", "mean", "std"])
    fig, ax = plt.subplots()
    notes = plot_fig3(ax, pd.DataFrame(rows), paper, {})
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("curl") for t in legend) and not any("sac_state" in t for t in legend)
    assert notes == ["Left out, fewer than six tasks: sac_state at 100k (1/6 tasks)"]
    assert notes[0] in [t.get_text() for t in ax.texts]
    plt.close(fig)

    fig, ax = plt.subplots()
    curves = pd.DataFrame(columns=["task", "env_step", "label", "seed", "score"])
    paper = pd.DataFrame([{"task": "finger_spin", "method": "CCFDM", "env_steps": 100_000,
                           "mean": 900.0, "std": 150.0}])
    plot_task(ax, "finger_spin", curves, {}, paper, 500_000, ours_labels=())
    assert "no runs of this suite yet" in [t.get_text() for t in ax.texts]
    assert "paper error bar clipped at 1000" in ax.get_legend_handles_labels()[1]
    plt.close(fig)


def test_method_colours_are_fixed_and_distinct():
    from matplotlib.colors import to_rgb

    from analysis.curves import method_colors

    a = method_colors(["drq", "DrQ-v2", "SAC-Pixel (paper)", "DrQ (paper)", "sac_pixel"])
    b = method_colors(["sac_pixel", "DrQ (paper)", "drq"])
    assert all(a[k] == b[k] for k in b), "the same method keeps its colour whatever else is plotted"
    rgb = [to_rgb(c) for c in a.values()]
    for i in range(len(rgb)):
        for j in range(i):
            assert sum((x - y) ** 2 for x, y in zip(rgb[i], rgb[j])) ** 0.5 > 0.25, (list(a)[i], list(a)[j])


# The pages' interval rule on the curves: below stats.ONE_MEAN_MIN_SEEDS seeds one thin line per seed and no band,
# at or above it the mean with its 95% t band.

def _seed_curves(label, seeds, steps=(10_000, 20_000, 30_000), task="cartpole_swingup"):
    import pandas as pd

    return pd.DataFrame([{"task": task, "env_step": s, "label": label, "seed": seed, "score": 100.0 * seed + s / 1000}
                         for seed in range(1, seeds + 1) for s in steps])


def _bands(ax):
    from matplotlib.collections import PolyCollection

    return [c for c in ax.collections if isinstance(c, PolyCollection)]


def _empty_paper():
    import pandas as pd

    return pd.DataFrame(columns=["task", "method", "env_steps", "mean", "std"])


def test_three_seeds_draw_one_line_per_seed_and_no_band():
    import matplotlib.pyplot as plt

    from analysis.curves import FIXED_COLORS, plot_task

    fig, ax = plt.subplots()
    plot_task(ax, "cartpole_swingup", _seed_curves("curl", 3), {"curl": FIXED_COLORS["curl"]}, _empty_paper(),
              100_000, ours_labels={"curl"})
    seed_lines = [ln for ln in ax.lines if ln.get_label() == "_seed"]
    assert len(seed_lines) == 3 and all(ln.get_color() == FIXED_COLORS["curl"] for ln in seed_lines)
    assert all(ln.get_linewidth() < 1 and ln.get_alpha() < 1 for ln in seed_lines)  # thin and lighter
    assert _bands(ax) == [], "no band at n = 3"
    assert ax.get_legend_handles_labels()[1] == ["curl (n=3, one line per seed)"]
    plt.close(fig)


def test_ten_seeds_draw_the_mean_with_its_t_band_and_seven_do_not():
    import matplotlib.pyplot as plt
    import numpy as np

    from analysis import stats
    from analysis.curves import curve_summary, plot_task

    fig, ax = plt.subplots()
    plot_task(ax, "cartpole_swingup", _seed_curves("DrQ-v2", 10), {"DrQ-v2": "#17becf"}, _empty_paper(), 100_000)
    assert len(_bands(ax)) == 1 and [ln for ln in ax.lines if ln.get_label() == "_seed"] == []
    assert ax.get_legend_handles_labels()[1] == ["DrQ-v2 (n=10, mean, 95% t band)"]
    plt.close(fig)
    points = _seed_curves("DrQ-v2", 10)
    first = curve_summary(points).iloc[0]
    seeds = points[points["env_step"] == 10_000]["score"].to_numpy(float)
    assert (first["low"], first["high"]) == tuple(stats.mean_interval(seeds))
    assert np.isnan(curve_summary(_seed_curves("DrQ-v2", 7))["low"]).all(), "one mean: no band at seven seeds"
    plt.close(fig)


def test_band_only_at_steps_with_ten_seeds_and_seed_lines_elsewhere():
    import matplotlib.pyplot as plt
    import numpy as np
    import pandas as pd

    from analysis import stats
    from analysis.curves import plot_task

    curves = pd.concat([_seed_curves("curl", 10, steps=(10_000, 20_000)),
                        _seed_curves("curl", 3, steps=(30_000, 40_000))], ignore_index=True)
    fig, ax = plt.subplots()
    plot_task(ax, "cartpole_swingup", curves, {"curl": "#1f77b4"}, _empty_paper(), 100_000, ours_labels={"curl"})
    (band,) = _bands(ax)
    assert band.get_paths()[0].vertices[:, 0].max() <= 20_000  # the band stops where n falls to 3
    seed_lines = [ln for ln in ax.lines if ln.get_label() == "_seed"]
    assert len(seed_lines) == 10  # ten seeds exist, but each is drawn only where fewer than the minimum are
    for ln in seed_lines:
        x, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
        assert set(x[~np.isnan(y)]) <= {30_000, 40_000}
    assert f"band where n ≥ {stats.ONE_MEAN_MIN_SEEDS}, else one line per seed" in ax.get_legend_handles_labels()[1][0]
    plt.close(fig)


def test_fig3_interval_only_where_every_task_has_seven_runs():
    import matplotlib.pyplot as plt
    import pandas as pd
    from matplotlib.container import ErrorbarContainer

    from analysis import BUDGETS
    from analysis.curves import plot_fig3

    def scores(label, seeds):
        return [{"column": label, "task": t, "env_steps": b, "score": 400.0 + 50 * s + 10 * i}
                for i, t in enumerate(TASKS) for b in BUDGETS for s in range(seeds)]

    rows = scores("curl", 7) + scores("rad", 7)
    rows = [r for r in rows if not (r["column"] == "rad" and r["task"] == TASKS[0] and r["score"] >= 550)]  # 3 runs
    fig, ax = plt.subplots()
    plot_fig3(ax, pd.DataFrame(rows), _empty_paper(), {})
    bars = {c.get_label(): c for c in ax.containers if isinstance(c, ErrorbarContainer)}
    assert list(bars) == ["curl [95% CI]"] and bars["curl [95% CI]"].has_yerr
    legend = ax.get_legend_handles_labels()[1]
    assert "rad [no interval: a task has n = 3 < 7 runs]" in legend
    plt.close(fig)


def _ablation_tree(root, make_run, eval_grid):
    for seed, final in zip((1, 2, 3), (600.0, 650.0, 700.0)):
        make_run(root, "cartpole_swingup", "ccfdm_code", seed, 100_000, eval_grid(final, 100_000))
        make_run(root, "cartpole_swingup", "curl", seed, 100_000, eval_grid(final - 100, 100_000))
    for ablation, final in (("no_fdm", 500.0), ("no_curiosity", 550.0), ("similarity_dot", 580.0)):
        make_run(root, "cartpole_swingup", f"ccfdm_code+{ablation}", 1, 100_000, eval_grid(final, 100_000))
    make_run(root, "cartpole_swingup", "ccfdm+batch_size_128", 1, 100_000, eval_grid(450.0, 100_000))
    return root


def test_ablations_have_their_own_panel_beside_their_base_in_distinct_colours(tmp_path, make_run, eval_grid,
                                                                           monkeypatch):
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb

    from analysis import curves

    panels = {}

    def record(fig, out_dir, name, formats):
        panels[name] = [(ax.get_xlim()[1], [(ln.get_label(), ln.get_color()) for ln in ax.lines
                                             if not ln.get_label().startswith("_")])
                        for ax in fig.axes if ax.axison]
        plt.close(fig)
        return []

    monkeypatch.setattr(curves, "_save", record)
    root = _ablation_tree(tmp_path / "runs", make_run, eval_grid)
    assert main(["--runs", str(root), "--out", str(tmp_path / "out")]) == 0
    task = panels["curves_cartpole_swingup"]
    assert [right for right, _ in task] == [100_000 * 1.03, 500_000 * 1.03, 100_000 * 1.03]  # no empty 500k
    methods, ablations = [[lab for lab, _ in lines] for _, lines in task[1:]]
    assert any(lab.startswith("curl (n=3") for lab in methods) and not any("+" in lab for lab in methods)
    assert sorted(lab.split(" (")[0] for lab in ablations) == [
        "ccfdm", "ccfdm+batch_size_128", "ccfdm_code", "ccfdm_code+no_curiosity", "ccfdm_code+no_fdm",
        "ccfdm_code+similarity_dot"]
    assert "ccfdm_code (base; n=3, one line per seed)" in ablations
    assert "ccfdm (base; no runs on this task)" in ablations
    assert not any("+" in lab for _, lines in panels["curves_all"] for lab, _ in lines)
    for _, lines in task + panels["curves_all"]:
        rgb = [to_rgb(c) for _, c in lines]
        for i in range(len(rgb)):
            for j in range(i):
                assert sum((x - y) ** 2 for x, y in zip(rgb[i], rgb[j])) ** 0.5 > 0.25, (lines[i], lines[j])
    base_colour = dict(task[0][1])["ccfdm_code (n=3, one line per seed)"]
    assert dict(task[2][1])["ccfdm_code (base; n=3, one line per seed)"] == base_colour  # fixed across panels


def test_ablation_colours_are_fixed_distinct_and_away_from_their_bases():
    from matplotlib.colors import to_rgb

    from analysis.curves import FIXED_COLORS, method_colors

    labels = ["ccfdm_code+no_fdm", "ccfdm_code+no_curiosity", "ccfdm+batch_size_128", "ccfdm_code+similarity_dot",
              "ccfdm", "ccfdm_code"]
    a = method_colors(labels)
    b = method_colors(list(reversed(labels)) + ["curl", "DrQ-v2"])
    assert all(a[k] == b[k] for k in a)
    assert a["ccfdm"] == FIXED_COLORS["ccfdm"] and a["ccfdm_code"] == FIXED_COLORS["ccfdm_code"]
    rgb = {k: to_rgb(v) for k, v in a.items()}
    for i, k in enumerate(labels):
        for other in labels[:i]:
            assert sum((x - y) ** 2 for x, y in zip(rgb[k], rgb[other])) ** 0.5 > 0.25, (k, other)


def test_every_two_colours_fig3_draws_are_apart():
    import itertools

    import matplotlib.pyplot as plt
    import pandas as pd

    from analysis import BUDGETS, PAPER_METHODS
    from analysis.curves import FIXED_COLORS, MIN_COLOR_DISTANCE, _distance, method_colors, plot_fig3

    labels = [lab for lab in FIXED_COLORS if not lab.endswith("(paper)")]
    runs = pd.DataFrame([{"column": lab, "task": t, "env_steps": b, "score": 500.0 + s}
                         for lab in labels for t in TASKS for b in BUDGETS for s in range(3)])
    paper = pd.DataFrame([{"task": t, "method": m, "env_steps": b, "mean": 500.0, "std": 50.0}
                          for m in PAPER_METHODS for t in TASKS for b in BUDGETS])
    fig, ax = plt.subplots()
    plot_fig3(ax, runs, paper, method_colors(labels + [f"{m} (paper)" for m in PAPER_METHODS]))
    used = {h.get_color() for h in ax.get_legend_handles_labels()[0]}
    assert len(used) == len(labels) + len(PAPER_METHODS)
    close = [(a, b) for a, b in itertools.combinations(sorted(used), 2) if _distance(a, b) < MIN_COLOR_DISTANCE]
    assert close == []
    notes = " ".join(t.get_text() for t in ax.texts)
    assert "copies CURL's Table 1" in notes and "no stated protocol" in notes
    plt.close(fig)

from analysis.curves import main
from analysis import TASKS


def test_curves_without_runs(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out"
    assert main(["--runs", str(empty), "--out", str(out), "--format", "png"]) == 0
    assert (out / "figures" / "fig3_mean_score.png").is_file()
    assert (out / "figures" / "curves_cheetah_run.png").is_file()


def test_each_task_figure_has_the_first_100k_beside_the_whole_axis(tmp_path, fixture_runs, monkeypatch):
    from analysis import curves

    right_ends = {}

    def record(fig, out_dir, name, formats):
        right_ends[name] = [ax.get_xlim()[1] for ax in fig.axes]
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

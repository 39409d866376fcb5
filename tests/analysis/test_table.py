import json
import re

import pandas as pd
import pytest

from analysis import BUDGETS, DEFAULT_METHODS, PAPER_METHODS, TASKS
from analysis.external import DRQV2, published_label
from analysis.table import main


def run_table(tmp_path, runs, *extra):
    out = tmp_path / "out"
    assert main(["--runs", str(runs), "--out", str(out), *extra]) == 0
    return out


def md_tables(md: str) -> list[list[list[str]]]:
    """Pipe tables of a markdown text, as lists of rows of cells."""
    tables, current = [], []
    for line in md.splitlines() + [""]:
        if line.startswith("|"):
            current.append([c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]])
        elif current:
            tables.append(current)
            current = []
    return tables


def cell(csv, task, column, budget):
    row = csv[(csv["task"] == task) & (csv["column"] == column) & (csv["env_steps"] == budget)]
    assert len(row) == 1
    return row.iloc[0]


def test_aggregation_on_fixture_runs(tmp_path, fixture_runs, capsys):
    out = run_table(tmp_path, fixture_runs, "--no-external")
    csv = pd.read_csv(out / "table.csv")
    c = cell(csv, "cartpole_swingup", "ccfdm", 100_000)
    assert (c["mean"], c["std"], c["n_seeds"], c["source"]) == (800.0, 100.0, 3, "ours")
    assert c["read_at_env_step"] == 100_000 and c["cell"] == "800 ± 100 (n=3)"
    one = cell(csv, "cartpole_swingup", "curl", 100_000)
    assert one["cell"] == "600 ± n/a (n=1)" and pd.isna(one["std"])
    w = cell(csv, "walker_walk", "ccfdm", 500_000)
    assert (w["mean"], w["n_seeds"]) == (625.0, 2)
    assert w["std"] == pytest.approx(pd.Series([500.0, 750.0]).std())
    assert cell(csv, "walker_walk", "ccfdm", 100_000)["mean"] == 125.0
    assert cell(csv, "finger_spin", "ccfdm", 100_000)["cell"] == "no run"
    assert cell(csv, "walker_walk", "curl", 500_000)["cell"] == "no run"  # only a running run
    paper = cell(csv, "cartpole_swingup", "CCFDM (paper)", 100_000)
    assert (paper["mean"], paper["std"], paper["source"]) == (785, 87, "paper")
    assert cell(csv, "cartpole_swingup", "SLAC (paper)", 100_000)["cell"] == "-"
    assert {"task", "method", "env_steps", "mean", "std", "n_seeds", "source", "read_at_env_step"} <= set(csv)
    assert len(csv) == len(TASKS) * len(BUDGETS) * (len(DEFAULT_METHODS) + len(PAPER_METHODS))

    md = (out / "table.md").read_text()
    assert "seed_4 (failed, last env_step 100000)" in md
    assert "(running, last env_step 300000)" in md
    ccfdm_lines = [line for line in md.splitlines() if line.startswith("make reproduce METHODS=ccfdm ")]
    assert 1 <= len(ccfdm_lines) <= 2, "one command per method and budget"
    assert any("finger_spin" in line for line in ccfdm_lines)
    assert not any("cartpole_swingup" in line and line.endswith("BUDGET=100000") for line in ccfdm_lines)
    stdout = capsys.readouterr().out
    assert "table.md" in stdout and "averaged in" in stdout


def test_markdown_and_latex_parse(tmp_path, fixture_runs):
    out = run_table(tmp_path, fixture_runs)
    tables = md_tables((out / "table.md").read_text())
    assert len(tables) == 4  # mean ± std, intervals, published curves' intervals, probability of improvement
    for rows in tables:
        assert len({len(r) for r in rows}) == 1
    main_table = tables[0]
    assert main_table[0][:3] == ["Env steps", "Task", "ccfdm"] and published_label(DRQV2) in main_table[0]
    assert len(main_table) == 2 + len(TASKS) * len(BUDGETS)

    tex = (out / "table.tex").read_text()
    assert tex.count(r"\begin{tabular}") == tex.count(r"\end{tabular}") == 4  # ours, the paper's, intervals, PoI
    assert tex.count(r"\begin{table*}") == tex.count(r"\end{table*}")
    for block in re.findall(r"\\begin\{tabular\}\{(\w+)\}(.*?)\\end\{tabular\}", tex, re.S):
        spec, body = block
        rows = [ln for ln in body.strip().splitlines() if ln.endswith(r"\\")]
        assert rows and all(len(re.findall(r"(?<!\\)&", r)) == len(spec) - 1 for r in rows)
    assert "800 $\\pm$ 100 (n=3)" in tex and "cartpole\\_swingup" in tex


def test_intervals_follow_the_rule_and_published_curves_of_another_protocol_stay_out_of_the_comparison(
        tmp_path, fixture_runs):
    out = run_table(tmp_path, fixture_runs)
    iv = pd.read_csv(out / "table_intervals.csv")
    ccfdm = iv[(iv["method"] == "ccfdm") & (iv["statistic"] == "iqm") & (iv["env_steps"] == 100_000)].iloc[0]
    assert ccfdm["n_tasks"] == 2 and ccfdm["n_runs"] == 5  # 3 cartpole + 2 walker
    assert ccfdm["value"] == pytest.approx(pd.Series([0.7, 0.8, 0.9, 0.1, 0.15]).pipe(
        lambda s: s.sort_values().iloc[1:4].mean()))
    assert pd.isna(ccfdm["ci_low"]), "3 and 2 seeds: below the rule, no interval"
    assert "n = 2 < 7 seeds: no interval (cartpole_swingup: 700, 800, 900; walker_walk: 100, 150)" in ccfdm["note"]
    drq = iv[(iv["method"] == published_label(DRQV2)) & (iv["statistic"] == "iqm") & (iv["env_steps"] == 500_000)
             ].iloc[0]
    assert drq["n_tasks"] == 4 and drq["n_runs"] == 40 and drq["ci_low"] < drq["value"] < drq["ci_high"]
    poi = iv[iv["statistic"] == "prob_improvement"]
    vs_curl = poi[(poi["versus"] == "curl") & (poi["env_steps"] == 100_000)].iloc[0]
    assert pd.isna(vs_curl["value"]), "700, 800, 900 all beat 600, yet 3 seeds against 1 decide nothing"
    assert vs_curl["note"] == ("n = 3 vs 1 < 7 seeds: no P(X > Y) (X cartpole_swingup: 700, 800, 900; "
                               "Y cartpole_swingup: 600)")
    assert set(poi["versus"]) == {"curl"}, "DrQ-v2 ran another protocol: not compared"
    md = (out / "table.md").read_text()
    block = md.split("### Published curves, another protocol")[1].split("###")[0]
    assert f"| {published_label(DRQV2)} |" in block and "action repeat 2 on every task" in block
    assert "| 100k | ccfdm | curl | - | 1 |" in md and "[CI n/a]" not in md


def test_probability_of_improvement_of_each_ccfdm_label_over_each_other_method(tmp_path, make_run, eval_grid):
    """Both presets of the method under study, and their ablations, against every other method: never against
    one another (the ablation table compares those); a P(X > Y) and its interval only at 7 seeds a side."""
    root = tmp_path / "runs"
    for seed, final in enumerate((700.0, 400.0, 650.0, 720.0, 690.0, 710.0, 730.0), 1):
        make_run(root, "cartpole_swingup", "ccfdm_code", seed, 100_000, eval_grid(final, 100_000))
    make_run(root, "cartpole_swingup", "ccfdm+batch_size_128", 1, 100_000, eval_grid(650.0, 100_000))
    for seed, final in enumerate((450.0, 500.0, 480.0, 800.0, 300.0, 460.0, 470.0), 1):
        make_run(root, "cartpole_swingup", "curl", seed, 100_000, eval_grid(final, 100_000))
    out = run_table(tmp_path, root, "--no-external")
    poi = pd.read_csv(out / "table_intervals.csv").query("statistic == 'prob_improvement'")
    poi = poi.set_index(["method", "versus"])
    assert set(poi.index) == {("ccfdm_code", "curl"), ("ccfdm+batch_size_128", "curl")}
    assert poi.loc[("ccfdm_code", "curl"), "value"] == pytest.approx(37 / 49)  # 400 beats 300 only, the rest 6 of 7
    low, high = poi.loc[("ccfdm_code", "curl"), ["ci_low", "ci_high"]]
    assert low <= 37 / 49 <= high and low < high  # seven seeds on each side: an interval
    assert pd.isna(poi.loc[("ccfdm+batch_size_128", "curl"), "value"]), "one seed: no P(X > Y)"
    md = (out / "table.md").read_text()
    assert "| 100k | ccfdm_code | curl | 0.755 [" in md
    assert "500k: no finished run of ccfdm or ccfdm_code" in md


def test_no_runs_still_writes_everything(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = run_table(tmp_path, empty)
    for name in ("table.md", "table.tex", "table.csv", "table_intervals.csv", "table_published.csv"):
        assert (out / name).is_file()
    md = (out / "table.md").read_text()
    assert "No finished runs found" in md and "Probability of improvement skipped" in md
    assert md.count("make reproduce") == len(DEFAULT_METHODS), "one 500k command per method fills every cell"
    assert f"make reproduce METHODS=curl TASKS={','.join(TASKS)} BUDGET=500000" in md
    csv = pd.read_csv(out / "table.csv")
    assert (csv.loc[csv["source"] == "ours", "cell"] == "no run").all()
    assert cell(csv, "finger_spin", "CCFDM (paper)", 500_000)["mean"] == 906
    assert "no finished runs" in capsys.readouterr().out


def test_bad_runs_are_footnoted(tmp_path, make_run):
    root = tmp_path / "runs"
    make_run(root, "reacher_easy", "ccfdm", 1, 100_000, {100_000: 500.0})
    bad = make_run(root, "reacher_easy", "ccfdm", 2, 100_000, {100_000: 900.0})
    (bad / "eval.csv").write_text((bad / "eval.csv").read_text()[:-8])  # truncated mid-row
    out = run_table(tmp_path, root, "--no-external")
    md = (out / "table.md").read_text()
    assert "Skipped (bad input" in md and "seed_2" in md
    assert cell(pd.read_csv(out / "table.csv"), "reacher_easy", "ccfdm", 100_000)["cell"] == "500 ± n/a (n=1)"


def test_cli_errors_name_the_option(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--runs", str(tmp_path / "nope")])
    assert "--runs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--external", str(tmp_path / "nope.csv")])
    assert "--external" in capsys.readouterr().err


def test_missing_cells_are_grouped_per_method():
    from analysis.table import missing_commands

    empty = pd.DataFrame([("curl", "cartpole_swingup", 500_000), ("curl", "cartpole_swingup", 100_000),
                          ("curl", "walker_walk", 100_000), ("rad", "reacher_easy", 500_000)],
                         columns=["method", "task", "env_steps"])
    assert missing_commands(empty) == [
        "make reproduce METHODS=curl TASKS=cartpole_swingup BUDGET=500000",  # gives its 100k cell too
        "make reproduce METHODS=curl TASKS=walker_walk BUDGET=100000",
        "make reproduce METHODS=rad TASKS=reacher_easy BUDGET=500000",
    ]


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    path = tmp_path / "a_file"
    path.write_text("x")
    with pytest.raises(SystemExit):
        main(["--out", str(path)])
    assert "--out" in capsys.readouterr().err and path.read_text() == "x"


def test_a_subset_of_methods_gets_just_those_columns(tmp_path, fixture_runs, capsys):
    out = run_table(tmp_path, fixture_runs, "--methods", "ccfdm", "curl")
    table = pd.read_csv(out / "table.csv")
    ours = set(table[table["source"] == "ours"]["column"])
    assert ours == {"ccfdm", "curl"}
    assert main(["--runs", str(fixture_runs), "--out", str(tmp_path / "o2"), "--methods", "foo"]) == 2
    assert "--methods: unknown method label(s) foo" in capsys.readouterr().err


def test_module_entry_point_and_no_torch(tmp_path, fixture_runs, repo):
    """`make table` runs exactly `python -m analysis.table`; the package must not pull in torch."""
    import subprocess
    import sys

    code = ("import runpy, sys; sys.argv = ['analysis.table', '--runs', sys.argv[1], '--out', sys.argv[2]]\n"
            "rc = 0\n"
            "try: runpy.run_module('analysis.table', run_name='__main__')\n"
            "except SystemExit as e: rc = e.code\n"
            "import analysis.curves\n"
            "assert 'torch' not in sys.modules, 'analysis imported torch'; sys.exit(rc)")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-c", code, str(fixture_runs), str(out)], cwd=repo,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "Warning" not in proc.stderr
    assert (out / "table.md").is_file() and "wrote" in proc.stdout


@pytest.mark.system
@pytest.mark.skipif(__import__("shutil").which("pdflatex") is None,
                    reason="no pdflatex (apt-get install texlive-latex-base texlive-latex-recommended)")
def test_latex_tables_compile_within_the_page_width(tmp_path, fixture_runs):
    import subprocess

    out = run_table(tmp_path, fixture_runs)
    tex = (out / "table.tex").read_text()
    assert "500k" in tex and "500K" not in tex, "budgets spelled as in table.md"
    assert "``no run''" in tex and "'no run'" not in tex, "typographic quotes"
    assert tex.count(r"\begin{table*}") >= 3 and r"\resizebox{\linewidth}" in tex
    (tmp_path / "doc.tex").write_text("\\documentclass{article}\n\\usepackage{booktabs,graphicx}\n"
                                      "\\begin{document}\n\\input{" + str(out / "table.tex") + "}\n\\end{document}\n")
    proc = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "doc.tex"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    log = (tmp_path / "doc.log").read_text(errors="replace")
    assert proc.returncode == 0, log[-2000:]
    assert "Overfull \\hbox" not in log, "a table is wider than the text"


def test_cells_whose_seeds_trained_at_different_thread_counts_are_noted(tmp_path, make_run):
    from analysis.runs import load_runs
    from analysis.table import thread_notes

    root = tmp_path / "runs"
    for seed, threads in ((1, 2), (2, 1), (3, 1)):
        run = make_run(root, "cartpole_swingup", "curl", seed, 100_000, {100_000: 400.0 + seed})
        meta = json.loads((run / "meta.json").read_text())
        (run / "meta.json").write_text(json.dumps({**meta, "threads": threads}))
    make_run(root, "cartpole_swingup", "rad", 1, 100_000, {100_000: 300.0})  # "device": "cpu": unknown count
    assert thread_notes(load_runs([root]).runs) == [
        "cartpole_swingup / curl (100k): seeds 2, 3 at 1 thread; seed 1 at 2 threads"]


def test_cells_whose_seeds_trained_on_different_cpu_platforms_or_from_a_changed_tree_are_noted(tmp_path, make_run):
    from analysis.runs import load_runs
    from analysis.table import platform_notes

    root = tmp_path / "runs"
    intel = "GenuineIntel AVX512 torch 2.13.0+cpu"
    for seed, segments in ((1, None), (2, [{"commit": "a" * 40, "dirty": True, "cpu_platform": intel},
                                           {"commit": "b" * 40, "dirty": False, "cpu_platform": intel}])):
        run = make_run(root, "cartpole_swingup", "curl", seed, 100_000, {100_000: 400.0 + seed})
        if segments:
            meta = json.loads((run / "meta.json").read_text())
            (run / "meta.json").write_text(json.dumps({**meta, "segments": segments}))
    assert platform_notes(load_runs([root]).runs) == [
        f"cartpole_swingup / curl (100k): seed 1 not recorded; seed 2 on {intel}"]
    md = (run_table(tmp_path, root, "--no-external") / "table.md").read_text()
    assert f"- CPU platform: cartpole_swingup / curl (100k): seed 1 not recorded; seed 2 on {intel}" in md
    assert "seed_2`: aaaaaaaaaa (dirty), bbbbbbbbbb" in md

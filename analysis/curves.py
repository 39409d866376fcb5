"""`python -m analysis.curves` (`make curves`): learning curves and the paper's Fig. 3.

Intervals follow the pages' rule: a curve's band, an interval of one mean, is the 95% one-sample t-interval
drawn only where the step has at least analysis.stats.ONE_MEAN_MIN_SEEDS seeds (where its coverage was measured
near nominal, analysis.coverage); Fig. 3's across-task interval only where every task has at least MIN_SEEDS
runs. Below that the figures show the seeds themselves instead.

Writes under --out/figures (default results/figures/):
    curves_<task>.png/.pdf   evaluation return vs environment steps: the first 100k env steps and the whole
                             axis side by side. Top row: the methods (labels without "+": ours, the published
                             DrQ-v2 curves, the paper's CCFDM numbers as stars). Bottom row, where the task has
                             any: the ablations (labels `<base>+<ablation>`) beside their base methods, in a
                             panel of their own. Per method and env step, with n seeds at that step:
                             n >= ONE_MEAN_MIN_SEEDS: the mean over seeds (thick line) and its 95% t band;
                             n <  ONE_MEAN_MIN_SEEDS: the mean (thick line) and one thin line per seed, no band.
                             Each legend entry says which, e.g. "curl (n=3, one line per seed)" or
                             "DrQ-v2 (published, DrQ-v2's protocol: action repeat 2, DDPG) (n=10, mean, 95% t
                             band)": a label of another protocol names it (analysis.external).
    curves_all.png/.pdf      the six tasks in one grid, the methods only (ablations: curves_<task>), same rule
    fig3_mean_score.png/.pdf mean normalised score over the six tasks at 100k and 500k, per method; a 95%
                             stratified bootstrap CI only where every task has at least MIN_SEEDS runs of the
                             method, else the point alone, labelled "no interval" (the paper's Fig. 3)

Colours: each label keeps one colour in every figure (FIXED_COLORS for the suite's methods, the DrQ-v2 curves
and the paper's columns); ablations take distinct colours of ABLATION_COLORS, none close to their bases'.
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
import pandas as pd

from analysis import (
    BUDGETS,
    MAX_RETURN,
    PAPER_METHODS,
    SAC_PIXEL_CAVEAT,
    TASKS,
    add_input_options,
    check_input_options,
    stats,
)
from analysis.collect import collect_and_report
from analysis.external import DRQV2, against_published, describe_placement, ours_label, published_label
from analysis.runs import curve_points
from ccfdm.harness.benchmark import budget_label

PAPER_FOCUS = "CCFDM"  # the paper's own numbers drawn as markers on the curves


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m analysis.curves", description=__doc__.split("\n")[0])
    add_input_options(parser, "output directory; figures go to DIR/figures (default: results/)")
    parser.add_argument("--max-env-step", type=int, default=max(BUDGETS), metavar="N",
                        help="right end of the x axis (default: 500000, the paper's longest budget)")
    parser.add_argument("--format", nargs="+", default=["png", "pdf"], choices=["png", "pdf", "svg"],
                        help="file formats (default: png pdf)")
    args = parser.parse_args(argv)
    check_input_options(parser, args)
    if args.max_env_step <= 0:
        parser.error(f"--max-env-step must be positive: {args.max_env_step}")
    args.methods = None  # collect() shares the table's options
    return args


def curve_summary(points: pd.DataFrame) -> pd.DataFrame:
    """Per env_step: mean over seeds, n, and the 95% one-sample t-interval of the mean where
    n >= stats.ONE_MEAN_MIN_SEEDS (nan below: no interval there, by the pages' rule)."""
    rows = []
    for step, g in points.groupby("env_step"):
        n = g["seed"].nunique() if "seed" in g else len(g)
        low, high = stats.mean_interval(g["score"].to_numpy(float)) if stats.supports_mean_interval(n) else \
            (np.nan, np.nan)
        rows.append({"env_step": step, "mean": g["score"].mean(), "low": low, "high": high, "n": n})
    return pd.DataFrame(rows, columns=["env_step", "mean", "low", "high", "n"])


def is_ablation(label: str) -> bool:
    """`<base>+<ablation>[+...]`: an ablation of a method of this suite."""
    return "+" in label


def ablation_base(label: str) -> str:
    return label.partition("+")[0]


def _save(fig, out_dir: Path, name: str, formats) -> list[Path]:
    paths = []
    for fmt in formats:
        path = out_dir / f"{name}.{fmt}"
        # No creation date (PDF) and no software stamp: the same runs give the same bytes, so a rerun
        # leaves git clean.
        metadata = {"CreationDate": None} if fmt == "pdf" else {"Software": None}
        fig.savefig(path, dpi=150, bbox_inches="tight", metadata=metadata)
        paths.append(path)
    plt.close(fig)
    return paths


# One colour per method in every figure, whatever runs exist: the suite's methods, the shipped DrQ-v2
# curves and the paper's columns each keep theirs (labels not listed take the leftover colours in order). Fig. 3
# draws them all in one panel, so every two are at least MIN_COLOR_DISTANCE apart.
FIXED_COLORS = {
    "ccfdm": "#d62728", "ccfdm_code": "#ff7f0e", "curl": "#1f77b4", "rad": "#2ca02c", "drq": "#9467bd",
    "sac_pixel": "#8c564b", "sac_state": "#7f7f7f", published_label(DRQV2): "#17becf", ours_label("drqv2"): "#004d40",
    "CCFDM (paper)": "#000000", "DrQ (paper)": "#e377c2", "SAC-CURL (paper)": "#393b79",
    "PlaNet (paper)": "#6c7a0e", "SAC-AE (paper)": "#b59410", "SLAC (paper)": "#7f2b0a",
    "SAC-Pixel (paper)": "#ddd618", "SAC-State (paper)": "#533cc6",
}
SPARE_COLORS = ("#aec7e8", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5")
# Ablations share a panel with their bases only: strong, mutually distinct colours (Dark2 and a few more), in
# sorted label order, skipping any too close to a base's colour.
ABLATION_COLORS = ("#1b9e77", "#7570b3", "#e7298a", "#66a61e", "#a6761d", "#000080", "#e6ab02", "#666666",
                   "#00bfff", "#8b0000")
MIN_COLOR_DISTANCE = 0.25  # RGB distance below which two lines of a panel read as the same colour


def _distance(a, b) -> float:
    from matplotlib.colors import to_rgb

    return float(np.linalg.norm(np.subtract(to_rgb(a), to_rgb(b))))


def method_colors(labels) -> dict:
    """Label -> colour. Plain labels: FIXED_COLORS, else the spare colours in the given order. Ablations
    (`<base>+...`): ABLATION_COLORS in sorted label order, none within MIN_COLOR_DISTANCE of a base's colour."""
    plain = [lab for lab in labels if not is_ablation(lab)]
    spare = iter(SPARE_COLORS * (1 + len(plain) // len(SPARE_COLORS)))
    colors = {lab: FIXED_COLORS.get(lab) or next(spare) for lab in plain}
    ablations = sorted({lab for lab in labels if is_ablation(lab)})
    bases = {colors.get(ablation_base(lab)) or FIXED_COLORS.get(ablation_base(lab)) for lab in ablations} - {None}
    palette = [c for c in ABLATION_COLORS if all(_distance(c, b) > MIN_COLOR_DISTANCE for b in bases)]
    palette = palette or list(ABLATION_COLORS)
    for i, lab in enumerate(ablations):
        colors[lab] = palette[i % len(palette)]
    return {lab: colors[lab] for lab in labels}


SEED_LINE = {"lw": 0.7, "alpha": 0.45}  # the thin per-seed lines below ONE_MEAN_MIN_SEEDS
MEAN_LINE = {"marker": "o", "markersize": 2.5, "lw": 1.6}


def curve_label(label: str, g: pd.DataFrame, s: pd.DataFrame, prefix: str = "") -> str:
    """E.g. 'curl (n=3, one line per seed)', 'DrQ-v2 (published, ...) (n=10, mean, 95% t band)'."""
    seeds = g["seed"].nunique()
    banded = s["low"].notna()
    if banded.all():
        how = "mean, 95% t band"
    elif not banded.any():
        how = "one seed" if seeds == 1 else "one line per seed"
    else:
        how = f"band where n ≥ {stats.ONE_MEAN_MIN_SEEDS}, else one line per seed"
    return f"{label} ({prefix}n={seeds}, {how})"


def draw_curve(ax, label: str, g: pd.DataFrame, color, prefix: str = "") -> None:
    """One label's curve under the pages' rule: the mean line; at steps with n >= ONE_MEAN_MIN_SEEDS seeds its 95%
    t band, at the other steps one thin line per seed (none with a single seed: the mean is it)."""
    s = curve_summary(g)
    banded = s["low"].notna().to_numpy()
    if (~banded).any() and g["seed"].nunique() > 1:
        thin = set(s.loc[~banded, "env_step"])
        for _, one in g.sort_values("env_step").groupby("seed", sort=True):
            y = one["score"].where(one["env_step"].isin(thin))
            ax.plot(one["env_step"], y, color=color, zorder=1, label="_seed", **SEED_LINE)
    if banded.any():
        ax.fill_between(s["env_step"], s["low"], s["high"], where=banded, color=color, alpha=0.2, lw=0,
                        zorder=1)
    ax.plot(s["env_step"], s["mean"], color=color, zorder=2, label=curve_label(label, g, s, prefix),
            **MEAN_LINE)


def plot_task(ax, task: str, curves: pd.DataFrame, colors: dict, paper: pd.DataFrame, max_step: int,
              ours_labels=(), labels=None, bases=()) -> None:
    """The curves of `task` up to `max_step`: every label, or those in `labels` (in that order); `bases` are
    drawn as the ablations' reference, labelled "(base; ...)". The paper's CCFDM numbers are drawn in a
    panel of plain methods only (labels None or without "+")."""
    sel = curves[(curves["task"] == task) & (curves["env_step"] <= max_step)]
    if labels is not None:
        sel = sel[sel["label"].isin(list(labels) + list(bases))]
    if not sel["label"].isin(list(ours_labels)).any():
        ax.text(0.5, 0.55, "no runs of this suite yet", transform=ax.transAxes, ha="center", va="center",
                fontsize=9, color="0.4")
    order = list(dict.fromkeys(list(bases) + list(labels if labels is not None else sel["label"])))
    for label in order:
        g = sel[sel["label"] == label]
        if label in bases and g.empty:  # say that the reference is missing, rather than leave it out silently
            ax.plot([], [], color=colors[label], label=f"{label} (base; no runs on this task)", **MEAN_LINE)
        elif not g.empty:
            draw_curve(ax, label, g, colors[label], prefix="base; " if label in bases else "")
    ablation_panel = labels is not None and any(is_ablation(lab) for lab in labels)
    ref = paper[(paper["task"] == task) & (paper["method"] == PAPER_FOCUS)]
    if len(ref) and not ablation_panel:
        ax.errorbar(ref["env_steps"], ref["mean"], yerr=ref["std"], fmt="*", color="black", ms=8, capsize=3,
                    label=f"{PAPER_FOCUS} (paper, mean ± std)")
        clipped = ref[ref["mean"] + ref["std"] > MAX_RETURN]
        if len(clipped):  # the axis ends at the maximum return: say where a bar runs past it
            ax.plot(clipped["env_steps"], [MAX_RETURN * 0.985] * len(clipped), "^", color="black", ms=5,
                    label="paper error bar clipped at 1000")
    ax.set_title(task)
    ax.set_xlim(0, max_step * 1.03)  # room for the markers at the last budget
    ax.set_ylim(0, MAX_RETURN)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return")
    ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: budget_label(int(x))))
    ax.grid(alpha=0.3)


RULE_TEXT = (f"thick line: mean over seeds; band: its 95% {stats.ONE_MEAN_METHOD} where n ≥ "
             f"{stats.ONE_MEAN_MIN_SEEDS} seeds; below {stats.ONE_MEAN_MIN_SEEDS} seeds no band, thin lines: one per "
             "seed")


def plot_fig3(ax, run_scores: pd.DataFrame, paper: pd.DataFrame, colors: dict) -> list[str]:
    """Mean over the six tasks of the per-task mean normalised score, per method and budget. Only a method
    with all six tasks at a budget enters (a mean over fewer tasks is not the same quantity); the others
    are named in a note under the plot. The 95% stratified bootstrap CI is drawn only where every task has
    at least stats.MIN_SEEDS runs (stats.supports_interval); else the point alone, labelled "no interval".
    Returns the notes."""
    series = []  # (label, budget, value, low, high, n_tasks, kind): kind "ci", "no interval" or "paper"
    left_out = []
    no_interval = {}  # label -> the fewest runs on a task, where that is below the rule
    for label in run_scores["column"].unique():
        for budget in BUDGETS:
            sel = run_scores[(run_scores["column"] == label) & (run_scores["env_steps"] == budget)]
            per_task = [sel.loc[sel["task"] == t, "score"].to_numpy(float) / MAX_RETURN
                        for t in TASKS if (sel["task"] == t).any()]
            if per_task and len(per_task) < len(TASKS):
                left_out.append(f"{label} at {budget_label(budget)} ({len(per_task)}/{len(TASKS)} tasks)")
            elif per_task:
                counts = [len(x) for x in per_task]
                if stats.supports_interval(*counts):
                    low, high = stats.stratified_bootstrap_ci(per_task, statistic="mean")
                    kind = "ci"
                else:
                    low, high, kind = np.nan, np.nan, "no interval"
                    no_interval[label] = min(min(counts), no_interval.get(label, min(counts)))
                series.append((label, budget, stats.mean_of_task_means(per_task), low, high, len(per_task), kind))
    for method in PAPER_METHODS:
        for budget in BUDGETS:
            sel = paper[(paper["method"] == method) & (paper["env_steps"] == budget) & paper["task"].isin(TASKS)]
            if 0 < sel["task"].nunique() < len(TASKS):
                n_tasks = sel["task"].nunique()
                left_out.append(f"{method} (paper) at {budget_label(budget)} ({n_tasks}/{len(TASKS)} tasks)")
            elif len(sel):
                series.append((f"{method} (paper)", budget, sel["mean"].mean() / MAX_RETURN, np.nan, np.nan,
                               len(sel), "paper"))
    labels = list(dict.fromkeys(s[0] for s in series))
    budgets = sorted(BUDGETS)
    width = 0.8 / max(len(labels), 1)
    for i, label in enumerate(labels):
        pts = [s for s in series if s[0] == label]
        xs = [budgets.index(s[1]) - 0.4 + width * (i + 0.5) for s in pts]
        ys = [s[2] for s in pts]
        color = colors.get(label, "gray")
        if pts[0][6] == "paper":
            ax.plot(xs, ys, "s", mfc="white", color=color, ms=6, label=label)
            continue
        ci = [s for s in pts if s[6] == "ci"]
        bare = [(x, s) for x, s in zip(xs, pts) if s[6] != "ci"]
        if ci:  # only points with an interval get an error bar
            cx = [x for x, s in zip(xs, pts) if s[6] == "ci"]
            err = np.array([[s[2] - s[3], s[4] - s[2]] for s in ci]).T
            ax.errorbar(cx, [s[2] for s in ci], yerr=err, fmt="o", color=color, capsize=3, ms=6,
                        label=label + " [95% CI]")
        if bare:
            fewest = no_interval[label]
            ax.plot([x for x, _ in bare], [s[2] for _, s in bare], "o", color=color, ms=6,
                    label=f"{label} [no interval: a task has n = {fewest} < {stats.MIN_SEEDS} runs]")
    ax.set_xticks(range(len(budgets)), [f"{budget_label(b)} environment steps" for b in budgets])
    ax.set_xlim(-0.5, len(budgets) - 0.5)
    ax.set_ylim(0, 1)
    ax.set_ylabel("mean normalised score (return / 1000)")
    ax.set_title("Score averaged over the six DMC tasks\nfilled: this suite's runs, with a 95% stratified bootstrap "
                 f"CI only where every task has ≥ {stats.MIN_SEEDS} runs (else none)\nhollow: the paper's Table 1, "
                 "no CI", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    if labels:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    notes = ["Left out, fewer than six tasks: " + "; ".join(left_out)] if left_out else []
    if "SAC-Pixel (paper)" in labels:
        notes.append(SAC_PIXEL_CAVEAT.replace("`", ""))
    text = "\n".join(textwrap.fill(note, 150) for note in notes)
    ax.text(0, -0.16, text, transform=ax.transAxes, fontsize=7, va="top")
    return notes


def _legend_entries(axes) -> dict:
    """One legend entry per label over several panels: per-task seed counts and drawings differ, so a label
    drawn differently on different tasks lists each, e.g. 'curl (n=3, one line per seed; n=1, one seed)'."""
    parts, handles = {}, {}
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            m = re.match(r"^(.*?) \((n=[^)]*)\)$", lab)
            name, how = (m.group(1), m.group(2)) if m else (lab, None)
            handles.setdefault(name, h)
            if how is not None and how not in parts.setdefault(name, []):
                parts[name].append(how)
    return {(f"{name} ({'; '.join(parts[name])})" if parts.get(name) else name): h for name, h in handles.items()}


def main(argv=None) -> int:
    args = parse_args(argv)
    data = collect_and_report(args)
    if data is None:
        return 2
    label_of = {(c.kind, c.method): c.label for c in data["columns"]}
    ours = curve_points(data["runset"])
    own_label_of_run = data["own_label_of_run"]
    ours["label"] = [label_of.get(("ours", m)) or own_label_of_run.get(path) or m
                     for m, path in zip(ours["method"], ours["origin"])]
    ext = data["curves"].copy()
    ext["label"] = [label_of[("external", m)] for m in ext["method"]]
    curves = pd.concat([ours, ext], ignore_index=True)

    all_labels = list(dict.fromkeys(list(curves["label"]) + list(data["run_scores"]["column"])
                                    + [f"{m} (paper)" for m in PAPER_METHODS]))
    all_labels += [b for b in dict.fromkeys(ablation_base(lab) for lab in all_labels if is_ablation(lab))
                   if b not in all_labels]  # an ablation's base is drawn (or named) beside it
    colors = method_colors(sorted(all_labels, key=lambda lab: (lab not in FIXED_COLORS, lab)))
    ours_labels = set(ours["label"])
    published = against_published(data["ext"])

    out_dir = args.out / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    zoom = min(BUDGETS)  # the sample-efficiency budget, where most runs of a CPU end: its own panel
    spans = [zoom, args.max_env_step] if args.max_env_step > zoom else [args.max_env_step]
    for task in TASKS:
        in_task = curves[curves["task"] == task]
        present = list(dict.fromkeys(in_task.sort_values("label", kind="stable")["label"]))
        methods = [lab for lab in present if not is_ablation(lab)]
        ablations = [lab for lab in present if is_ablation(lab)]
        bases = list(dict.fromkeys(ablation_base(lab) for lab in ablations))
        rows = [("methods", methods, (), spans)]
        if ablations:  # a panel of their own; its whole-axis panel only where an ablation runs past the zoom
            longest = in_task.loc[in_task["label"].isin(ablations), "env_step"].max()
            rows.append(("ablations beside their base", ablations, bases,
                         [sp for sp in spans if sp == spans[0] or longest > zoom]))
        # Each row's legend in the cells right of its panels (a column of its own), never over a curve.
        fig = plt.figure(figsize=(5 * len(spans) + 3.6, 3.7 * len(rows)), layout="constrained")
        grid = fig.add_gridspec(len(rows), len(spans) + 1, width_ratios=[1] * len(spans) + [0.72])
        for r, (what, labels, row_bases, row_spans) in enumerate(rows):
            for c, span in enumerate(row_spans):
                ax = fig.add_subplot(grid[r, c])
                plot_task(ax, task, curves, colors, data["paper"], span, ours_labels, labels=labels,
                          bases=row_bases)
                ax.set_title(f"{task}: {what}, to {budget_label(span)} env steps", fontsize=9)
            legend_ax = fig.add_subplot(grid[r, len(row_spans):])
            legend_ax.set_axis_off()
            legend_ax.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="upper left", borderaxespad=0)
            checks = published[published["task"] == task]
            if what == "methods" and len(checks):  # our runs of a published protocol among its seeds (table.md)
                legend_ax.text(0, 0, "\n".join(textwrap.fill(f"{budget_label(r.env_steps)}: {describe_placement(r)}",
                                                             60) for r in checks.itertuples()),
                               transform=legend_ax.transAxes, fontsize=6.5, va="bottom")
        fig.suptitle(RULE_TEXT, fontsize=9)
        written += _save(fig, out_dir, f"curves_{task}", args.format)

    # The grid of six tasks: the methods only (ablations are drawn in each task's own figure).
    method_labels = [lab for lab in dict.fromkeys(curves.sort_values("label", kind="stable")["label"])
                     if not is_ablation(lab)]
    fig, axes = plt.subplots(2, 3, figsize=(14, 8), sharex=True, sharey=True)
    for ax, task in zip(axes.ravel(), TASKS):
        plot_task(ax, task, curves, colors, data["paper"], args.max_env_step, ours_labels, labels=method_labels)
    handles = _legend_entries(axes.ravel())
    fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=min(len(handles), 3), fontsize=8)
    fig.suptitle("Evaluation return of the methods (ablations: curves_<task>)\n" + RULE_TEXT, fontsize=10)
    rows_of_legend = -(-len(handles) // 3)
    fig.tight_layout(rect=(0, 0.025 * rows_of_legend + 0.01, 1, 0.95))
    written += _save(fig, out_dir, "curves_all", args.format)

    fig, ax = plt.subplots(figsize=(8, 4.5))
    plot_fig3(ax, data["run_scores"], data["paper"], colors)
    written += _save(fig, out_dir, "fig3_mean_score", args.format)

    print(f"wrote {len(written)} files under {out_dir}")
    if ours.empty:
        print("no finished runs: plotted the published curves and the paper's numbers only")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`python -m analysis.curves` (`make curves`): learning curves and the paper's Fig. 3.

Writes under --out/figures (default results/figures/):
    curves_<task>.png/.pdf   evaluation return vs environment steps, mean over seeds with a 95%
                             bootstrap band, one line per method (ours and published curves): the
                             first 100k env steps and the whole axis side by side
    curves_all.png/.pdf      the six tasks in one grid
    fig3_mean_score.png/.pdf mean normalised score over the six tasks at 100k and 500k, per method,
                             with 95% stratified bootstrap CIs (the paper's Fig. 3)
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402,F401
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from analysis import (BUDGETS, MAX_RETURN, PAPER_METHODS, TASKS, add_input_options,  # noqa: E402
                      check_input_options)
from analysis import stats
from ccfdm.harness.protocol import budget_label  # noqa: E402
from analysis.runs import curve_points  # noqa: E402
from analysis.collect import collect_and_report  # noqa: E402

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
    """Per env_step: mean over seeds, 95% bootstrap CI of the mean (nan with one seed), n."""
    rows = []
    for step, g in points.groupby("env_step"):
        low, high = stats.mean_ci_over_seeds(g["score"])
        rows.append({"env_step": step, "mean": g["score"].mean(), "low": low, "high": high, "n": len(g)})
    return pd.DataFrame(rows, columns=["env_step", "mean", "low", "high", "n"])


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
# curves and the paper's columns each keep theirs (labels not listed take the leftover colours in order).
FIXED_COLORS = {
    "ccfdm": "#d62728", "ccfdm_code": "#ff7f0e", "curl": "#1f77b4", "rad": "#2ca02c", "drq": "#9467bd",
    "sac_pixel": "#8c564b", "sac_state": "#7f7f7f", "DrQ-v2": "#17becf",
    "CCFDM (paper)": "#000000", "DrQ (paper)": "#e377c2", "SAC-CURL (paper)": "#393b79",
    "PlaNet (paper)": "#637939", "SAC-AE (paper)": "#8c6d31", "SLAC (paper)": "#843c39",
    "SAC-Pixel (paper)": "#bcbd22", "SAC-State (paper)": "#5254a3",
}
SPARE_COLORS = ("#aec7e8", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#dbdb8d", "#9edae5")


def method_colors(labels) -> dict:
    spare = iter(SPARE_COLORS * (1 + len(labels) // len(SPARE_COLORS)))
    return {lab: FIXED_COLORS.get(lab) or next(spare) for lab in labels}


def plot_task(ax, task: str, curves: pd.DataFrame, colors: dict, paper: pd.DataFrame, max_step: int,
              ours_labels=()) -> None:
    sel = curves[(curves["task"] == task) & (curves["env_step"] <= max_step)]
    if not sel["label"].isin(list(ours_labels)).any():
        ax.text(0.5, 0.55, "no runs of this suite yet", transform=ax.transAxes, ha="center", va="center",
                fontsize=9, color="0.4")
    for label, g in sel.groupby("label", sort=False):
        s = curve_summary(g)
        seeds = g["seed"].nunique()
        line, = ax.plot(s["env_step"], s["mean"], marker="o", markersize=2.5, lw=1.5, color=colors[label],
                        label=f"{label} ({seeds} seed{'s' if seeds != 1 else ''})")
        # NaN bounds (steps with one seed) leave a gap in the band: just the point there.
        if s["low"].notna().any():
            ax.fill_between(s["env_step"], s["low"], s["high"], color=line.get_color(), alpha=0.2, lw=0)
    ref = paper[(paper["task"] == task) & (paper["method"] == PAPER_FOCUS)]
    if len(ref):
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


def plot_fig3(ax, run_scores: pd.DataFrame, paper: pd.DataFrame, colors: dict) -> None:
    """Mean over the six tasks of the per-task mean normalised score, per method and budget. Only a method
    with all six tasks at a budget enters (a mean over fewer tasks is not the same quantity); the others
    are named in a note under the plot. Returns the notes."""
    series = []  # (label, budget, value, low, high, n_tasks, has_ci)
    left_out = []
    for label in run_scores["column"].unique():
        for budget in BUDGETS:
            sel = run_scores[(run_scores["column"] == label) & (run_scores["env_steps"] == budget)]
            per_task = [sel.loc[sel["task"] == t, "score"].to_numpy(float) / MAX_RETURN
                        for t in TASKS if (sel["task"] == t).any()]
            if per_task and len(per_task) < len(TASKS):
                left_out.append(f"{label} at {budget_label(budget)} ({len(per_task)}/{len(TASKS)} tasks)")
            elif per_task:
                low, high = stats.stratified_bootstrap_ci(per_task, statistic="mean")
                series.append((label, budget, stats.mean_of_task_means(per_task), low, high, len(per_task), True))
    for method in PAPER_METHODS:
        for budget in BUDGETS:
            sel = paper[(paper["method"] == method) & (paper["env_steps"] == budget) & paper["task"].isin(TASKS)]
            if 0 < sel["task"].nunique() < len(TASKS):
                n_tasks = sel["task"].nunique()
                left_out.append(f"{method} (paper) at {budget_label(budget)} ({n_tasks}/{len(TASKS)} tasks)")
            elif len(sel):
                series.append((f"{method} (paper)", budget, sel["mean"].mean() / MAX_RETURN, np.nan, np.nan,
                               len(sel), False))
    labels = list(dict.fromkeys(s[0] for s in series))
    budgets = sorted(BUDGETS)
    width = 0.8 / max(len(labels), 1)
    for i, label in enumerate(labels):
        pts = [s for s in series if s[0] == label]
        xs = [budgets.index(s[1]) - 0.4 + width * (i + 0.5) for s in pts]
        ys = [s[2] for s in pts]
        err = np.array([[s[2] - s[3], s[4] - s[2]] if not np.isnan(s[3]) else [0, 0] for s in pts]).T
        paper_pt = not pts[0][6]
        ax.errorbar(xs, ys, yerr=err, fmt="s" if paper_pt else "o", mfc="white" if paper_pt else None,
                    color=colors.get(label, "gray"), capsize=3, ms=6,
                    label=label + ("" if paper_pt else " [95% CI]"))
    ax.set_xticks(range(len(budgets)), [f"{budget_label(b)} environment steps" for b in budgets])
    ax.set_xlim(-0.5, len(budgets) - 0.5)
    ax.set_ylim(0, 1)
    ax.set_ylabel("mean normalised score (return / 1000)")
    ax.set_title("Score averaged over the six DMC tasks\n(filled: per-run data with 95% stratified bootstrap CI;"
                 " hollow: paper's Table 1, no CI)", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    if labels:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    notes = ["Left out, fewer than six tasks: " + "; ".join(left_out)] if left_out else []
    for i, note in enumerate(notes):
        ax.text(0, -0.16 - 0.06 * i, note, transform=ax.transAxes, fontsize=7, va="top", wrap=True)
    return notes


def main(argv=None) -> int:
    args = parse_args(argv)
    data = collect_and_report(args)
    if data is None:
        return 2
    label_of = {(c.kind, c.method): c.label for c in data["columns"]}
    ours = curve_points(data["runset"])
    ours["label"] = [label_of.get(("ours", m), m) for m in ours["method"]]
    ext = data["curves"].copy()
    ext["label"] = [label_of[("external", m)] for m in ext["method"]]
    curves = pd.concat([ours, ext], ignore_index=True)

    all_labels = list(dict.fromkeys(list(curves["label"]) + list(data["run_scores"]["column"])
                                    + [f"{m} (paper)" for m in PAPER_METHODS]))
    colors = method_colors(sorted(all_labels, key=lambda lab: (lab not in FIXED_COLORS, lab)))
    ours_labels = set(ours["label"])

    out_dir = args.out / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    zoom = min(BUDGETS)  # the sample-efficiency budget, where most runs of a CPU end: its own panel
    for task in TASKS:
        spans = [zoom, args.max_env_step] if args.max_env_step > zoom else [args.max_env_step]
        fig, axes = plt.subplots(1, len(spans), figsize=(5 * len(spans), 3.6), squeeze=False)
        for ax, span in zip(axes[0], spans):
            plot_task(ax, task, curves, colors, data["paper"], span, ours_labels)
            ax.set_title(f"{task}, to {budget_label(span)} env steps", fontsize=9)
        axes[0][-1].legend(fontsize=7, loc="best")
        fig.suptitle("mean over seeds; band: 95% bootstrap CI over seeds", fontsize=9)
        fig.tight_layout()
        written += _save(fig, out_dir, f"curves_{task}", args.format)

    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5), sharex=True, sharey=True)
    for ax, task in zip(axes.ravel(), TASKS):
        plot_task(ax, task, curves, colors, data["paper"], args.max_env_step, ours_labels)
    handles = {}  # one legend entry per method; seed counts differ per task, so drop them here
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(re.sub(r" \(\d+ seeds?\)$", "", lab), h)
    fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=min(len(handles), 6), fontsize=8)
    fig.suptitle("Evaluation return (mean over seeds; band: 95% bootstrap CI over seeds)")
    fig.tight_layout(rect=(0, 0.06, 1, 0.96))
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

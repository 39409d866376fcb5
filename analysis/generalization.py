"""The generalization table and figure (part of `make table`), from the runs' generalization.csv files.

Per task, method and setting: the mean over seeds (± sample std, as in Table 1; n/a for one seed) of each
run's mean return under the setting, and the ratio of that mean to the same runs' `clean` mean (1.0: no
loss under the change). The settings are this suite's own (`ccfdm/generalize.py`), not DMControl-GB's.

The figure (results/figures/generalization.png), one row per task and suite version, two panels:
    left   the absolute return under each setting: a bar per method and setting at the mean over seeds, and
           one dot per seed where n >= 2 (a single seed is the bar itself); no error bars at all
    right  the ratio of that mean to the same runs' clean mean (a line at 1 = no loss; the clean bar, 1 by
           definition, is left out), since under a colour change every method falls to 100-200 and the
           ratios alone would hide how low
Methods run down the y axis with their seed counts, plain methods first, then ablations (`<base>+<ablation>`)
under a dashed line. Following the pages' rule (analysis.stats.MIN_SEEDS) the figure draws no interval below
MIN_SEEDS seeds, and the seeds are drawn instead.

Writes results/generalization.md, results/generalization.csv and results/figures/generalization.png.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analysis.runs import run_label
from ccfdm.harness.run_record.layout import GENERALIZATION_CSV, META_NAME
from ccfdm.harness.run_record.record import read_meta

COLUMNS = ["task", "method", "setting", "mean", "std", "n_seeds", "ratio_to_clean", "checkpoint_env_step",
           "suite_version"]
COMMAND = "make generalize RUN=<run_dir>"


def load(roots: list[Path]) -> tuple[pd.DataFrame, list[str]]:
    """One row per run and setting: task, method, seed, setting, mean_return, checkpoint env step, version."""
    rows, skipped = [], []
    for root in roots:
        for path in sorted(Path(root).rglob(GENERALIZATION_CSV)) if Path(root).is_dir() else []:
            try:
                meta = read_meta(path.with_name(META_NAME))
                method, refused = run_label(path.parent, meta)
                if refused:
                    raise ValueError(refused)
                frame = pd.read_csv(path)
                frame["mean_return"] = frame["mean_return"].astype(float)
            except (OSError, ValueError, KeyError) as err:
                skipped.append(f"`{path}`: {type(err).__name__}: {err}")
                continue
            for r in frame.itertuples():
                rows.append({"task": meta.get("task"), "method": method, "seed": meta.get("seed"),
                             "setting": r.setting, "mean_return": r.mean_return,
                             "checkpoint_env_step": int(r.checkpoint_env_step), "suite_version": int(r.suite_version)})
    return pd.DataFrame(rows, columns=["task", "method", "seed", "setting", "mean_return", "checkpoint_env_step",
                                       "suite_version"]), skipped


def summarise(per_run: pd.DataFrame) -> pd.DataFrame:
    out = []
    for (task, method, version), g in per_run.groupby(["task", "method", "suite_version"], sort=True):
        clean = g[g["setting"] == "clean"]["mean_return"].mean()
        settings = list(dict.fromkeys(g["setting"]))
        for setting in settings:
            s = g[g["setting"] == setting]
            mean = s["mean_return"].mean()
            out.append({"task": task, "method": method, "setting": setting, "mean": mean,
                        "std": s["mean_return"].std(ddof=1),  # sample std; NaN for one seed
                        "n_seeds": s["seed"].nunique(),
                        "ratio_to_clean": mean / clean if clean else np.nan,
                        "checkpoint_env_step": ";".join(str(x) for x in sorted(set(s["checkpoint_env_step"]))),
                        "suite_version": version})
    return pd.DataFrame(out, columns=COLUMNS)


def render_md(summary: pd.DataFrame, skipped: list[str]) -> str:
    md = ["# Generalization under visual change", "",
          "Returns of each run's final checkpoint under the visual perturbations of `ccfdm/generalize.py` "
          "(deterministic policy, the runs' evaluation seeds, 10 episodes per setting in the protocol): "
          "mean ± sample std over seeds ('± n/a': one seed), and the ratio of the mean to the same runs' `clean` "
          "mean (1.00: no loss). "
          "The settings are this suite's own, not DMControl-GB's (other colours, videos): the numbers are not "
          "comparable with its published tables.", ""]
    if summary.empty:
        md += [f"No run has generalization results yet: `{COMMAND}` evaluates a run with a checkpoint.", ""]
    for (task, version), g in summary.groupby(["task", "suite_version"], sort=True):
        settings = list(dict.fromkeys(g["setting"]))
        md += [f"## {task} (suite version {version})", "",
               "| method | seeds | checkpoint env step | " + " | ".join(settings) + " |",
               "|---|---|---|" + "---|" * len(settings)]
        for method, m in g.groupby("method", sort=True):
            cells = []
            for setting in settings:
                row = m[m["setting"] == setting]
                if row.empty:
                    cells.append("no run")
                    continue
                r = row.iloc[0]
                std = "n/a" if pd.isna(r["std"]) else f"{r['std']:.1f}"
                cells.append(f"{r['mean']:.1f} ± {std} ({r['ratio_to_clean']:.2f})")
            md.append(f"| {method} | {int(m['n_seeds'].max())} | {m['checkpoint_env_step'].iloc[0]} | "
                      + " | ".join(cells) + " |")
        md.append("")
    if skipped:
        md += ["## Skipped (unreadable)", ""] + [f"- {s}" for s in skipped] + [""]
    return "\n".join(md)


# One colour per setting, by family: greys for clean, blues (light to dark: easy to hard) for colour, oranges for
# camera, gold for light. Settings not listed take the spare colours in order.
SETTING_COLORS = {"clean": "#4d4d4d", "color_easy": "#9ecae1", "color_medium": "#4292c6", "color_hard": "#08306b",
                  "camera_easy": "#fdae6b", "camera_hard": "#d94801", "light": "#e6c229"}
SPARE_SETTING_COLORS = ("#2ca02c", "#9467bd", "#e377c2", "#8c564b", "#17becf", "#bcbd22")
BAR = 0.8  # the height of one method's group of bars (1 = no gap between methods)


def _setting_colors(settings) -> dict:
    spare = iter(SPARE_SETTING_COLORS * (1 + len(settings)))
    return {s: SETTING_COLORS.get(s) or next(spare) for s in settings}


def _method_order(methods) -> list[str]:
    """Plain methods first, then ablations (`<base>+<ablation>`), each sorted."""
    return sorted(methods, key=lambda m: ("+" in m, m))


def figure(summary: pd.DataFrame, per_run: pd.DataFrame | None = None):
    """The figure as a matplotlib Figure (see the module docstring); `per_run` (load's rows) adds the seeds'
    dots where a method has at least two seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = list(summary.groupby(["task", "suite_version"], sort=True)) if not summary.empty else []
    if not groups:
        fig, ax = plt.subplots(figsize=(8, 2.5))
        ax.text(0.5, 0.5, f"no generalization results yet\n({COMMAND})", ha="center", va="center")
        ax.set_axis_off()
        return fig
    heights = [0.62 * g["method"].nunique() * max(1, g["setting"].nunique() / 7) + 1.2 for _, g in groups]
    fig, axes = plt.subplots(len(groups), 2, figsize=(12, sum(heights) + 0.6), squeeze=False, sharey="row",
                             gridspec_kw={"height_ratios": heights, "width_ratios": [1.25, 1]},
                             layout="constrained")
    all_settings = list(dict.fromkeys(summary["setting"]))
    colors = _setting_colors(all_settings)
    seeds_drawn = False
    for (ax_abs, ax_ratio), ((task, version), g) in zip(axes, groups):
        methods, settings = _method_order(g["method"].unique()), list(dict.fromkeys(g["setting"]))
        step = BAR / len(settings)
        n_of = g.groupby("method")["n_seeds"].max()
        for i, setting in enumerate(settings):
            row = g[g["setting"] == setting].set_index("method").reindex(methods)
            y = np.arange(len(methods)) - BAR / 2 + step * (i + 0.5)
            ax_abs.barh(y, row["mean"], step, color=colors[setting], label=setting)
            if setting != "clean":  # 1 by definition
                ax_ratio.barh(y, row["ratio_to_clean"], step, color=colors[setting])
            if per_run is None:
                continue
            for j, method in enumerate(methods):
                runs = per_run[(per_run["task"] == task) & (per_run["suite_version"] == version)
                               & (per_run["method"] == method) & (per_run["setting"] == setting)]
                if runs["seed"].nunique() >= 2:  # one seed: the bar is the seed
                    ax_abs.plot(runs["mean_return"], [y[j]] * len(runs), "o", ms=2.4, mfc="white", mec="black",
                                mew=0.7, zorder=3, label="_seed")
                    seeds_drawn = True
        labels = [f"{m} (n={int(n_of[m])})" for m in methods]
        ax_abs.set_yticks(np.arange(len(methods)), labels, fontsize=8)
        ax_abs.set_ylim(len(methods) - 0.5, -0.5)  # the first method on top, each group's first setting on top
        first_ablation = next((j for j, m in enumerate(methods) if "+" in m), None)
        for ax in (ax_abs, ax_ratio):
            ax.grid(axis="x", alpha=0.3)
            ax.tick_params(axis="x", labelsize=8)
            if first_ablation:  # plain methods above the line, ablations below
                ax.axhline(first_ablation - 0.5, color="0.3", lw=0.8, ls="--")
        if first_ablation:
            ax_abs.text(990, first_ablation - 0.5, "ablations (<base>+<ablation>) below the line", ha="right",
                        va="center", fontsize=7, color="0.3", bbox={"facecolor": "white", "edgecolor": "none",
                                                                     "pad": 1})
        ax_abs.set_xlim(0, 1000)
        ax_abs.set_xlabel("episode return", fontsize=9)
        ax_abs.set_title(f"{task} (suite version {version}): return under each setting\nbar: mean over seeds; "
                         "dots: the seeds (where n ≥ 2); no error bars", fontsize=9)
        top = np.nanmax(g["ratio_to_clean"].to_numpy(float), initial=1.0)
        ax_ratio.set_xlim(0, max(1.1, float(np.ceil(top * 10 + 0.5) / 10)))
        ax_ratio.axvline(1.0, color="black", lw=0.8)
        ax_ratio.set_xlabel("mean under the setting / mean of the same runs on clean", fontsize=9)
        ax_ratio.set_title("ratio to clean (1 = no loss; clean, 1 by definition, not drawn)", fontsize=9)
        ax_ratio.tick_params(axis="y", left=False)
    handles, names = axes[0, 0].get_legend_handles_labels()
    keep = [(h, n) for h, n in zip(handles, names) if not n.startswith("_")]
    if seeds_drawn:
        from matplotlib.lines import Line2D

        keep.append((Line2D([], [], ls="", marker="o", ms=3, mfc="white", mec="black", mew=0.7), "one seed"))
    fig.legend([h for h, _ in keep], [n for _, n in keep], loc="outside upper center", ncol=len(keep),
               fontsize=8, frameon=False)
    fig.get_layout_engine().set(h_pad=0.08, w_pad=0.08)
    return fig


def plot(summary: pd.DataFrame, path: Path, per_run: pd.DataFrame | None = None) -> Path:
    import matplotlib.pyplot as plt

    fig = figure(summary, per_run)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return path


def report(roots: list[Path], out: Path, figures: Path) -> list[Path]:
    per_run, skipped = load(roots)
    summary = summarise(per_run)
    paths = [out / "generalization.md", out / "generalization.csv"]
    paths[0].write_text(render_md(summary, skipped))
    summary.to_csv(paths[1], index=False, float_format="%.4f")
    paths.append(plot(summary, figures / "generalization.png", per_run))
    return paths

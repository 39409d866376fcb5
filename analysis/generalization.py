"""The generalization table and figure (part of `make table`), from the runs' generalization.csv files.

Per task, method and setting: the mean over seeds (± sample std, as in Table 1; n/a for one seed) of each
run's mean return under the setting, and the ratio of that mean to the same runs' `clean` mean (1.0: no
loss under the change). The settings are this suite's own (`ccfdm/generalize.py`), not DMControl-GB's.

Writes results/generalization.md, results/generalization.csv and results/figures/generalization.png.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analysis.runs import run_label
from ccfdm.harness.records import GENERALIZATION_CSV, META_NAME, read_meta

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


def plot(summary: pd.DataFrame, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = sorted(summary["task"].unique()) if not summary.empty else []
    fig, axes = plt.subplots(1, max(len(tasks), 1), figsize=(6 * max(len(tasks), 1), 3.6), squeeze=False)
    if not tasks:
        axes[0, 0].text(0.5, 0.5, f"no generalization results yet\n({COMMAND})", ha="center", va="center")
        axes[0, 0].set_axis_off()
    for ax, task in zip(axes[0], tasks):
        g = summary[summary["task"] == task]
        methods, settings = sorted(g["method"].unique()), list(dict.fromkeys(g["setting"]))
        width = 0.8 / len(settings)
        for i, setting in enumerate(settings):
            s = g[g["setting"] == setting].set_index("method").reindex(methods)
            ax.bar(np.arange(len(methods)) + i * width, s["mean"], width, yerr=s["std"].fillna(0), label=setting,
                   capsize=2)
        ax.set_xticks(np.arange(len(methods)) + 0.4 - width / 2, methods, rotation=20)
        ax.set_ylim(0, 1000)
        ax.set_title(f"{task}: return per setting (mean ± std over seeds)")
        ax.legend(fontsize=7, ncol=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return path


def report(roots: list[Path], out: Path, figures: Path) -> list[Path]:
    per_run, skipped = load(roots)
    summary = summarise(per_run)
    paths = [out / "generalization.md", out / "generalization.csv"]
    paths[0].write_text(render_md(summary, skipped))
    summary.to_csv(paths[1], index=False, float_format="%.4f")
    paths.append(plot(summary, figures / "generalization.png"))
    return paths

"""The generalization page and figure (part of `make table`), from the runs' generalization.csv files.

The one statistic, on this page, in its figure and in the claims ledger (`per_run_scores`):
    a run's ratio under a setting   its return under the setting / its clean return (`setting_ratio`)
    a run's score                   the mean of its ratios over the perturbed settings (`run_score`)
    a method's figure               the mean over its seeds of the runs' numbers (`mean_over_seeds`)
The ratio of two means (mean perturbed / mean clean) is used nowhere.

`clean` is a fresh evaluation: the generalization tool's own episodes of the checkpoint, the same episodes
(initial states) as every perturbed setting, so each ratio changes only what the camera sees. Table 1's number
for the same checkpoint (the run's eval.csv return at the checkpoint's env step) plays other episodes; it is
shown beside the fresh one, as the row `eval_at_checkpoint` in the csv.

A ratio falls as the clean return rises wherever perturbed returns have a floor (every method falls to 100-200
under a colour change), so methods are also compared at the same clean return (`ancova`): per task and suite
version, by least squares over all runs, score = alpha_method + b (clean - mean clean), one slope b for every
method (fitted from the differences between a method's own runs), and alpha_method its score read at the mean
clean return. Intervals follow the pages' rule (analysis.stats.MIN_SEEDS seeds, else none).

The figure (results/figures/generalization.png), one row per task and suite version, three panels:
    left    the absolute return under each setting, clean included: a bar per method and setting at the mean
            over seeds, and one dot per seed where n >= 2 (a single seed is the bar itself); no error bars
    middle  the mean over seeds of the runs' ratios to clean per perturbed setting (a line at 1 = no loss)
    right   each run's score against its clean return, the fitted parallel lines over each method's own runs,
            and the mean clean return at which the adjusted scores are read
Methods run down the y axis of the first two panels with their seed counts, plain methods first, then ablations
(`<base>+<ablation>`) under a dashed line. The settings are this suite's own (`ccfdm/generalize.py`), not
DMControl-GB's.

Writes results/generalization.md, results/generalization.csv and results/figures/generalization.png.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from analysis.runs import display_path, read_eval_csv, run_label
from analysis.stats import CONFIDENCE, MIN_SEEDS, no_interval_why, supports_interval
from ccfdm.harness.run_record import EVAL_NAME, GENERALIZATION_CSV, META_NAME, read_meta

LOAD_COLUMNS = ["task", "method", "seed", "setting", "mean_return", "episodes", "checkpoint_env_step",
                "suite_version", "eval_return", "run"]
SCORE_COLUMNS = ["task", "method", "seed", "env_steps", "clean", "score", "eval_return", "suite_version", "run"]
COLUMNS = ["task", "method", "setting", "mean", "std", "n_seeds", "mean_ratio_to_clean", "checkpoint_env_step",
           "suite_version"]
EVAL_ROW = "eval_at_checkpoint"  # the csv's row of Table 1's number, beside the settings
COMMAND = "make generalize RUN=<run_dir>"


def eval_return_at(run_dir: Path, env_step: int) -> float:
    """The run's eval.csv mean return at exactly `env_step` (Table 1's number there); NaN where it has none."""
    path = Path(run_dir) / EVAL_NAME
    if not path.is_file():
        return np.nan
    evals = read_eval_csv(path)  # EvalFormatError (a ValueError) where it cannot be trusted
    at = evals.loc[evals["env_step"] == env_step, "mean_return"]
    return float(at.iloc[0]) if len(at) else np.nan


def load(roots: list[Path]) -> tuple[pd.DataFrame, list[str]]:
    """One row per run and setting (LOAD_COLUMNS): the run's mean return under the setting, the episodes it played,
    its checkpoint env step and suite version, its eval.csv return at that step, and the run's path."""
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
                steps = {int(s): eval_return_at(path.parent, int(s)) for s in set(frame["checkpoint_env_step"])}
            except (OSError, ValueError, KeyError) as err:
                skipped.append(f"`{path}`: {type(err).__name__}: {err}")
                continue
            for r in frame.itertuples():
                rows.append({"task": meta.get("task"), "method": method, "seed": meta.get("seed"),
                             "setting": r.setting, "mean_return": r.mean_return, "episodes": int(r.episodes),
                             "checkpoint_env_step": int(r.checkpoint_env_step), "suite_version": int(r.suite_version),
                             "eval_return": steps[int(r.checkpoint_env_step)], "run": display_path(path.parent)})
    return pd.DataFrame(rows, columns=LOAD_COLUMNS), skipped


def setting_ratio(setting_return, clean_return):
    """A run's ratio under a setting: its return under the setting / its clean return (1: no loss)."""
    return np.asarray(setting_return, float) / clean_return


def run_score(perturbed_returns, clean_return: float) -> float:
    """A run's score: the mean over its perturbed settings of its ratio to its clean return."""
    return float(np.mean(setting_ratio(perturbed_returns, clean_return)))


def mean_over_seeds(values) -> float:
    """A method's figure: the mean over its seeds of one number per run."""
    return float(np.mean(np.asarray(values, float)))


def _run_keys(per_run: pd.DataFrame) -> list[str]:
    """The columns that name one run in load's rows: its path, or in a frame without one its task, method, seed
    and checkpoint step."""
    return ["run"] if "run" in per_run else ["task", "method", "seed", "checkpoint_env_step"]


def per_run_scores(per_run: pd.DataFrame) -> pd.DataFrame:
    """One row per run with a positive clean return and at least one perturbed setting (SCORE_COLUMNS): its fresh
    clean return, its score (`run_score`), its eval.csv return at the checkpoint, env_steps the checkpoint's."""
    rows = []
    for _, g in per_run.groupby(_run_keys(per_run), sort=False):
        clean = g.loc[g["setting"] == "clean", "mean_return"]
        perturbed = g.loc[g["setting"] != "clean", "mean_return"]
        if not len(clean) or not clean.iloc[0] > 0 or not len(perturbed):
            continue
        first = g.iloc[0]
        rows.append({"task": first["task"], "method": first["method"], "seed": first["seed"],
                     "env_steps": int(g["checkpoint_env_step"].max()), "clean": float(clean.iloc[0]),
                     "score": run_score(perturbed, float(clean.iloc[0])),
                     "eval_return": float(first.get("eval_return", np.nan)),
                     "suite_version": int(first.get("suite_version", 0)), "run": first.get("run", "")})
    out = pd.DataFrame(rows, columns=SCORE_COLUMNS)
    return out.sort_values(["task", "method", "seed", "env_steps"]).reset_index(drop=True)


def _with_ratios(per_run: pd.DataFrame) -> pd.DataFrame:
    """load's rows with each run's ratio to its own clean return (NaN where it has no positive clean return)."""
    clean = per_run[per_run["setting"] == "clean"]
    key = _run_keys(per_run)
    clean = clean.set_index(key)["mean_return"].rename("clean")
    out = per_run.join(clean, on=key)
    out["ratio"] = setting_ratio(out["mean_return"], out["clean"].where(out["clean"] > 0))
    return out


def _summary_row(task, method, setting, values, seeds, steps, version, ratios=None) -> dict:
    return {"task": task, "method": method, "setting": setting, "mean": mean_over_seeds(values),
            "std": pd.Series(values, dtype=float).std(ddof=1),  # sample std, as in Table 1; NaN for one seed
            "n_seeds": pd.Series(seeds).nunique(),
            "mean_ratio_to_clean": mean_over_seeds(ratios.dropna()) if ratios is not None and ratios.notna().any()
            else np.nan,
            "checkpoint_env_step": ";".join(str(x) for x in sorted(set(steps))), "suite_version": version}


def summarise(per_run: pd.DataFrame) -> pd.DataFrame:
    """Per task, method, suite version and setting (COLUMNS): mean ± sample std over seeds of the runs' returns and
    the mean over seeds of their ratios to clean; first the row EVAL_ROW of the runs' eval.csv returns."""
    out = []
    rows = _with_ratios(per_run)
    for (task, method, version), g in rows.groupby(["task", "method", "suite_version"], sort=True):
        runs = g.drop_duplicates(_run_keys(g))
        if "eval_return" in runs and runs["eval_return"].notna().any():
            have = runs[runs["eval_return"].notna()]
            out.append(_summary_row(task, method, EVAL_ROW, have["eval_return"], have["seed"],
                                    have["checkpoint_env_step"], version))
        for setting in dict.fromkeys(g["setting"]):
            s = g[g["setting"] == setting]
            out.append(_summary_row(task, method, setting, s["mean_return"], s["seed"], s["checkpoint_env_step"],
                                    version, s["ratio"]))
    return pd.DataFrame(out, columns=COLUMNS)


def ancova(clean, score, methods, confidence: float = CONFIDENCE) -> dict:
    """Least squares of score = alpha_method + b (clean - mean clean) over runs (one slope for every method).

    Returns the mean clean return (`center`), the slope `b`, each method's `adjusted` score alpha_method (its
    score read at the mean clean return), their standard errors, the residual degrees of freedom `df`, the t
    quantile for `confidence`, and `identified` (False where no method has two runs of different clean return:
    the slope is then not determined and neither is any adjusted score)."""
    clean, score, methods = np.asarray(clean, float), np.asarray(score, float), np.asarray(methods)
    names = sorted(set(methods))
    center = float(clean.mean()) if len(clean) else np.nan
    design = np.column_stack([(methods == m).astype(float) for m in names] + [clean - center])
    coef, _, rank, _ = np.linalg.lstsq(design, score, rcond=None) if len(score) else (None, None, 0, None)
    identified = rank == len(names) + 1
    nan = dict.fromkeys(names, np.nan)
    out = {"center": center, "b": np.nan, "b_se": np.nan, "adjusted": dict(nan), "adjusted_se": dict(nan),
           "df": len(score) - len(names) - 1, "t": np.nan, "identified": bool(identified)}
    if not identified:
        return out
    out["b"], out["adjusted"] = float(coef[-1]), dict(zip(names, map(float, coef[:-1])))
    if out["df"] > 0:
        residual_var = float(np.sum((score - design @ coef) ** 2) / out["df"])
        se = np.sqrt(np.diag(residual_var * np.linalg.inv(design.T @ design)))
        out["b_se"], out["adjusted_se"] = float(se[-1]), dict(zip(names, map(float, se[:-1])))
        out["t"] = float(stats.t.ppf(0.5 + confidence / 2, out["df"]))
    return out


def rank_correlation(clean, score) -> float:
    """Spearman's rank correlation of the runs' scores with their clean returns (NaN below three runs)."""
    if len(clean) < 3:
        return np.nan
    with warnings.catch_warnings():  # constant input: NaN, said on the page as n/a
        warnings.simplefilter("ignore")
        return float(stats.spearmanr(clean, score).statistic)


def outside_others(scores: pd.DataFrame, method: str) -> bool:
    """Whether a method's clean returns lie wholly outside the range of every other method's runs."""
    own, others = scores[scores["method"] == method]["clean"], scores[scores["method"] != method]["clean"]
    return bool(len(others)) and (own.max() < others.min() or own.min() > others.max())


def _fmt(value: float, digits: int = 2) -> str:
    return "n/a" if pd.isna(value) else f"{value:.{digits}f}"


def _returns_table(g: pd.DataFrame, scores: pd.DataFrame, episodes: list[int]) -> list[str]:
    settings = [s for s in dict.fromkeys(g["setting"]) if s != EVAL_ROW]
    episodes = "; ".join(str(e) for e in sorted(set(episodes))) or "its"
    heads = [f"{EVAL_ROW}: Table 1's return (eval.csv)",
             f"clean (fresh evaluation: the generalization tool's own {episodes} episodes)"]
    heads += [s for s in settings if s != "clean"] + ["score (mean ratio over the settings)"]
    md = ["| method | seeds | checkpoint env step | " + " | ".join(heads) + " |", "|---|---|---|" + "---|" * len(heads)]
    for method, m in g.groupby("method", sort=True):
        cells = []
        for setting in [EVAL_ROW, *settings]:
            row = m[m["setting"] == setting]
            if row.empty:
                cells.append("no run" if setting != EVAL_ROW else "no eval at the step")
                continue
            r = row.iloc[0]
            cell = f"{r['mean']:.1f} ± {_fmt(r['std'], 1)}"
            cells.append(cell if setting in (EVAL_ROW, "clean") else f"{cell} ({_fmt(r['mean_ratio_to_clean'])})")
        s = scores[scores["method"] == method]["score"]
        cells.append(f"{mean_over_seeds(s):.2f} ± {_fmt(s.std(ddof=1))}" if len(s) else "no clean return")
        md.append(f"| {method} | {int(m['n_seeds'].max())} | {m['checkpoint_env_step'].iloc[0]} | "
                  + " | ".join(cells) + " |")
    return md


def _runs_table(scores: pd.DataFrame) -> list[str]:
    md = ["| method | seed | checkpoint env step | Table 1's return (eval.csv) | clean (fresh) | score |",
          "|---|---|---|---|---|---|"]
    for r in scores.sort_values(["method", "seed"]).itertuples():
        md.append(f"| {r.method} | {r.seed} | {r.env_steps} | {_fmt(r.eval_return, 1)} | {r.clean:.1f} | "
                  f"{r.score:.3f} |")
    return md


def _adjusted_rows(scores: pd.DataFrame, fit: dict) -> list[str]:
    md = [f"| method | seeds | clean (fresh): mean (range) | score | adjusted score at clean {fit['center']:.1f} | "
          f"adjustment | {CONFIDENCE:.0%} interval |", "|---|---|---|---|---|---|---|"]
    for method, m in scores.groupby("method", sort=True):
        n, adjusted = m["seed"].nunique(), fit["adjusted"][method]
        raw = mean_over_seeds(m["score"])
        spread = f"{m['clean'].min():.0f}-{m['clean'].max():.0f}" if len(m) > 1 else "one run"
        if pd.isna(fit["t"]) or not supports_interval(n):
            interval = no_interval_why(n) if not supports_interval(n) else "no residual degrees of freedom"
        else:
            half = fit["t"] * fit["adjusted_se"][method]
            interval = f"[{adjusted - half:.2f}, {adjusted + half:.2f}]"
        md.append(f"| {method} | {n} | {m['clean'].mean():.1f} ({spread}) | {raw:.2f} | {_fmt(adjusted)} | "
                  f"{_fmt(adjusted - raw, 2) if not pd.isna(adjusted) else 'n/a'} | {interval} |")
    return md


def _slope_text(scores: pd.DataFrame, fit: dict) -> str:
    if not fit["identified"]:
        return "The slope is not determined: no method has two runs of different clean return."
    informing = [int(n) for n in scores.groupby("method")["seed"].nunique() if n > 1]
    if pd.isna(fit["t"]) or not supports_interval(*informing):
        interval = no_interval_why(*informing) if not supports_interval(*informing) else "no interval (df = 0)"
    else:
        half = fit["t"] * fit["b_se"]
        interval = f"{CONFIDENCE:.0%} interval [{100 * (fit['b'] - half):.3f}, {100 * (fit['b'] + half):.3f}]"
    return (f"Pooled slope b = {100 * fit['b']:.3f} score per 100 of clean return ({interval}; fitted from the "
            f"methods with two or more runs, {len(informing)} of {scores['method'].nunique()}).")


def _limits_text(scores: pd.DataFrame, fit: dict) -> str:
    away = [m for m, g in scores.groupby("method", sort=True)
            if not g["clean"].min() <= fit["center"] <= g["clean"].max()]
    outside = [m for m in sorted(scores["method"].unique()) if outside_others(scores, m)]
    seeds = scores.groupby("method")["seed"].nunique()
    few = int((seeds < MIN_SEEDS).sum())
    text = ("Limits: the adjustment assumes the score is linear in the clean return with one slope for every "
            "method; with a floor under the perturbed returns the ratio falls more like 1 / clean, so a line is a "
            f"first approximation. It is fitted over {len(scores)} runs of {len(seeds)} methods, {few or 'none'} "
            f"with fewer than {MIN_SEEDS} seeds. A method's adjusted score moves its own runs along the pooled line "
            "to the mean clean return: ")
    text += (f"it lies outside the clean returns of the runs of {', '.join(away)} (as it does for any method with "
             "one run), so their adjusted scores extrapolate. " if away else "every method has runs on both sides of "
             "it. ")
    if outside:
        text += (f"The clean returns of {', '.join(outside)} lie outside every other method's, so their adjusted "
                 "scores rest on the line alone. ")
    return text + "An adjusted score is a model's reading, not a measured return."


def _adjusted_section(scores: pd.DataFrame) -> list[str]:
    if scores.empty:
        return ["No run with a clean return and a perturbed setting: nothing to compare.", ""]
    fit = ancova(scores["clean"], scores["score"], scores["method"])
    rho = rank_correlation(scores["clean"], scores["score"])
    md = ["### At the same clean return", "",
          f"Spearman's rank correlation of the runs' scores with their clean returns, all methods: "
          f"{_fmt(rho)} (n = {len(scores)} runs). Least squares over the runs (an analysis of covariance): score = "
          "alpha_method + b (clean - mean clean), one slope b for every method; alpha_method, the adjusted score, "
          "is the method's score read at the mean clean return, the adjustment what that moved it from its seeds' "
          f"mean. {_slope_text(scores, fit)}", ""]
    if fit["identified"]:
        md += _adjusted_rows(scores, fit) + [""]
    return md + [_limits_text(scores, fit), ""]


def render_md(summary: pd.DataFrame, skipped: list[str], scores: pd.DataFrame | None = None,
              episodes: pd.DataFrame | None = None) -> str:
    """The page: per task and suite version, the returns under each setting, the runs, and the comparison at the
    same clean return. `scores` is per_run_scores' frame; `episodes` (task, suite_version, episodes) names the
    clean evaluation's episode counts."""
    scores = scores if scores is not None else pd.DataFrame(columns=SCORE_COLUMNS)
    md = ["# Generalization under visual change", "",
          "Returns of each run's checkpoint under the visual perturbations of `ccfdm/generalize.py` (deterministic "
          "policy, the evaluation environment's seeds, the same episodes under every setting): mean ± sample std "
          "over seeds ('± n/a': one seed). `clean` is a fresh evaluation of the checkpoint on those episodes; "
          "Table 1's return for the same checkpoint (eval.csv at its env step) plays other episodes and stands "
          "beside it.", "",
          "One statistic on every page (here, in the figure and in `results/claims.md`): a run's ratio under a "
          "setting is its return there / its own clean return; a run's score is the mean of its ratios over the "
          "perturbed settings; a method's figure is the mean over its seeds of its runs' numbers (in brackets beside "
          "each setting, and the score column). 1.00: no loss. Where perturbed returns have a floor a ratio falls as "
          "the clean return rises, so the scores are also compared at the same clean return, below each table.", "",
          "The settings are this suite's own, not DMControl-GB's (other colours, videos): the numbers are not "
          "comparable with its published tables.", ""]
    if summary.empty:
        md += [f"No run has generalization results yet: `{COMMAND}` evaluates a run with a checkpoint.", ""]
    for (task, version), g in summary.groupby(["task", "suite_version"], sort=True):
        played = [] if episodes is None else episodes[(episodes["task"] == task)
                                                      & (episodes["suite_version"] == version)]["episodes"].tolist()
        runs = scores[(scores["task"] == task) & (scores["suite_version"] == version)]
        md += [f"## {task} (suite version {version})", ""] + _returns_table(g, runs, played) + [""]
        md += ["### Runs", ""] + _runs_table(runs) + [""] + _adjusted_section(runs)
    if skipped:
        md += ["## Skipped (unreadable)", ""] + [f"- {s}" for s in skipped] + [""]
    return "\n".join(md)


# One colour per setting, by family: greys for clean, blues (light to dark: easy to hard) for colour, oranges for
# camera, gold for light. Settings not listed take the spare colours in order.
SETTING_COLORS = {"clean": "#4d4d4d", "color_easy": "#9ecae1", "color_medium": "#4292c6", "color_hard": "#08306b",
                  "camera_easy": "#fdae6b", "camera_hard": "#d94801", "light": "#e6c229"}
SPARE_SETTING_COLORS = ("#2ca02c", "#9467bd", "#e377c2", "#8c564b", "#17becf", "#bcbd22")
METHOD_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
                 "#17becf")
METHOD_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*")
BAR = 0.8  # the height of one method's group of bars (1 = no gap between methods)


def _setting_colors(settings) -> dict:
    spare = iter(SPARE_SETTING_COLORS * (1 + len(settings)))
    return {s: SETTING_COLORS.get(s) or next(spare) for s in settings}


def _method_order(methods) -> list[str]:
    """Plain methods first, then ablations (`<base>+<ablation>`), each sorted."""
    return sorted(methods, key=lambda m: ("+" in m, m))


def _draw_bars(ax_abs, ax_ratio, g, runs, colors, methods) -> bool:
    """The bars of both panels and the seeds' dots (`runs`: load's rows of this task and suite version, or None);
    whether any dot was drawn."""
    settings, seeds_drawn = list(dict.fromkeys(g["setting"])), False
    step = BAR / len(settings)
    for i, setting in enumerate(settings):
        row = g[g["setting"] == setting].set_index("method").reindex(methods)
        y = np.arange(len(methods)) - BAR / 2 + step * (i + 0.5)
        ax_abs.barh(y, row["mean"], step, color=colors[setting], label=setting)
        if setting != "clean":  # 1 by definition
            ax_ratio.barh(y, row["mean_ratio_to_clean"], step, color=colors[setting])
        if runs is None:
            continue
        for j, method in enumerate(methods):
            seeds = runs[(runs["method"] == method) & (runs["setting"] == setting)]
            if seeds["seed"].nunique() >= 2:  # one seed: the bar is the seed
                ax_abs.plot(seeds["mean_return"], [y[j]] * len(seeds), "o", ms=2.4, mfc="white", mec="black",
                            mew=0.7, zorder=3, label="_seed")
                seeds_drawn = True
    return seeds_drawn


def _draw_scatter(ax, runs: pd.DataFrame, methods: list[str]):
    """Each run's score against its clean return, the fitted parallel lines over each method's own runs, and the
    mean clean return."""
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=8)
    ax.set_xlabel("clean return (fresh evaluation)", fontsize=9)
    ax.set_ylabel("score (mean ratio to clean)", fontsize=9)
    if runs.empty:
        ax.set_title("no run with a clean return", fontsize=9)
        return
    fit = ancova(runs["clean"], runs["score"], runs["method"])
    for k, method in enumerate(methods):
        m = runs[runs["method"] == method]
        if m.empty:
            continue
        color = METHOD_COLORS[k % len(METHOD_COLORS)]
        ax.plot(m["clean"], m["score"], METHOD_MARKERS[k % len(METHOD_MARKERS)], ls="", ms=4.5, color=color,
                mec="black", mew=0.4, label=method)
        if fit["identified"] and len(m) > 1:
            x = np.array([m["clean"].min(), m["clean"].max()])
            ax.plot(x, fit["adjusted"][method] + fit["b"] * (x - fit["center"]), "-", color=color, lw=1.2,
                    label="_fit")
    ax.axvline(fit["center"], color="0.3", lw=0.8, ls=":", label="_center")
    ax.set_ylim(bottom=0)
    rho = rank_correlation(runs["clean"], runs["score"])
    slope = f"b = {100 * fit['b']:.3f} per 100 of clean" if fit["identified"] else "not determined"
    ax.set_title(f"each run's score against its clean return\nSpearman {_fmt(rho)} (n = {len(runs)}); lines: one "
                 f"slope,\n{slope}; dotted: the mean clean return", fontsize=9)
    ax.legend(fontsize=6.5, loc="lower left", frameon=True, framealpha=0.85, handletextpad=0.3, borderpad=0.3,
              labelspacing=0.25)


def figure(summary: pd.DataFrame, per_run: pd.DataFrame | None = None):
    """The figure as a matplotlib Figure (see the module docstring); `per_run` (load's rows) adds the seeds'
    dots where a method has at least two seeds, and the panel of scores against clean returns."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summary = summary[summary["setting"] != EVAL_ROW]
    groups = list(summary.groupby(["task", "suite_version"], sort=True)) if not summary.empty else []
    if not groups:
        fig, ax = plt.subplots(figsize=(8, 2.5))
        ax.text(0.5, 0.5, f"no generalization results yet\n({COMMAND})", ha="center", va="center")
        ax.set_axis_off()
        return fig
    scores = per_run_scores(per_run) if per_run is not None else None
    heights = [max(0.62 * g["method"].nunique() * max(1, g["setting"].nunique() / 7) + 1.2, 3.4) for _, g in groups]
    fig, axes = plt.subplots(len(groups), 3 if scores is not None else 2, figsize=(13, sum(heights) + 0.6),
                             squeeze=False, gridspec_kw={"height_ratios": heights,
                                                         "width_ratios": [1.25, 1, 1.1][:3 if scores is not None
                                                                                        else 2]},
                             layout="constrained")
    colors = _setting_colors(list(dict.fromkeys(summary["setting"])))
    seeds_drawn = False
    for row_axes, ((task, version), g) in zip(axes, groups):
        ax_abs, ax_ratio = row_axes[0], row_axes[1]
        ax_ratio.sharey(ax_abs)
        methods = _method_order(g["method"].unique())
        runs = None if per_run is None else per_run[(per_run["task"] == task) & (per_run["suite_version"] == version)]
        seeds_drawn |= _draw_bars(ax_abs, ax_ratio, g, runs, colors, methods)
        n_of = g.groupby("method")["n_seeds"].max()
        ax_abs.set_yticks(np.arange(len(methods)), [f"{m} (n={int(n_of[m])})" for m in methods], fontsize=8)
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
        ax_abs.set_title(f"{task} (suite version {version})\nreturn under each setting: bar at the mean over "
                         "seeds,\ndots: the seeds (where n ≥ 2); no error bars", fontsize=9)
        top = np.nanmax(g["mean_ratio_to_clean"].to_numpy(float), initial=1.0)
        ax_ratio.set_xlim(0, max(1.1, float(np.ceil(top * 10 + 0.5) / 10)))
        ax_ratio.axvline(1.0, color="black", lw=0.8)
        ax_ratio.set_xlabel("ratio to clean (mean over seeds)", fontsize=9)
        ax_ratio.set_title("each run's return under the setting / its clean\nreturn, mean over seeds (1 = no loss;"
                           "\nclean, 1 by definition, not drawn)", fontsize=9)
        ax_ratio.tick_params(axis="y", left=False, labelleft=False)
        if scores is not None:
            _draw_scatter(row_axes[2], scores[(scores["task"] == task) & (scores["suite_version"] == version)],
                          methods)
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
    summary, scores = summarise(per_run), per_run_scores(per_run)
    episodes = per_run[per_run["setting"] == "clean"][["task", "suite_version", "episodes"]].drop_duplicates()
    paths = [out / "generalization.md", out / "generalization.csv"]
    paths[0].write_text(render_md(summary, skipped, scores, episodes))
    summary.to_csv(paths[1], index=False, float_format="%.4f")
    paths.append(plot(summary, figures / "generalization.png", per_run))
    return paths

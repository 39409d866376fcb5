"""The ablation table (part of `make table`): each ablation run beside its base method.

A label `<base>+<ablation>` of our finished runs, whose last part is an ablation of
`ccfdm/config/ablations.yaml`, is compared with `<base>` like with like: on the same task, budget and seeds (the
seeds both have). Per row: each side's mean over those seeds, the base's full spread beside it (mean ± sd over all
its seeds, n), and the difference (base - ablation on the common seeds, analysis.stats.DIFFERENCE_SIGN). Its
95% paired t-interval (of the per-seed differences) is given only under the pages' interval rule
(analysis.stats.MIN_SEEDS seeds per side); below it the row says why, and a row whose |difference| is within the
base's seed sd says so: the base's own seeds differ by as much (NA where the base has one seed: no sd). Scores
are read as in Table 1 (the finished run's evaluation at exactly the budget). What each ablation removes:
docs/presets.md. Rows whose two sides trained at different CPU thread counts or on different CPU platforms
(meta.json `threads`, `cpu_platform`) are listed under the table.

Writes results/ablations.md and results/ablations.csv.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from analysis import BUDGETS, TASKS
from analysis.runs import MIXED_COMPUTE_WHY, describe_platforms, describe_seeds, describe_threads
from analysis.stats import (
    DIFFERENCE_SIGN,
    MIN_SEEDS,
    PAIRED_METHOD,
    difference_interval,
    no_interval_why,
    supports_interval,
)
from ccfdm.harness.ablations import ablation_overrides, ablations, split_label
from ccfdm.harness.benchmark import budget_label

COLUMNS = ["env_steps", "task", "ablation", "base", "seeds", "n", "ablation_mean", "base_mean", "difference",
           "ci_low", "ci_high", "base_all_mean", "base_all_sd", "base_all_n", "within_base_sd", "note",
           "threads_note", "platforms_note"]
# What a row's two sides may differ in beyond the ablation: column of analysis.runs.RUN_COLUMNS, its name in
# the notes, how a value reads, whether an unknown value counts (a thread count missing from old records says
# nothing; a platform missing is itself a difference), and the note column it fills.
COMPUTE = (("threads", "threads", describe_threads, False, "threads_note"),
           ("platforms", "CPU platform", describe_platforms, True, "platforms_note"))


def split_ablation(label: str) -> tuple[str, str] | None:
    """'ccfdm_code+no_fdm' -> ('ccfdm_code', 'no_fdm'); a label whose last part is no ablation -> None."""
    base, _, last = label.rpartition("+")
    return (base, last) if base and last in ablations() and split_label(last) == [last] else None


def compute_differences(sides: list[tuple[str, pd.Series]], runs: pd.DataFrame) -> dict[str, str]:
    """Per COMPUTE column where the scored runs of a row's two sides (label, their `origin` by seed) differ:
    each value's runs, e.g. 'ccfdm_code+no_fdm seed 1 at 1 thread; ccfdm_code seeds 1, 2 at 2 threads'."""
    by_path = runs.set_index("path")
    used = pd.DataFrame([{"label": label, "seed": seed, **by_path.loc[path, [c for c, *_ in COMPUTE]].to_dict()}
                         for label, origins in sides for seed, path in origins.items()])
    notes = {}
    for column, _, describe, unknown_counts, note in COMPUTE:
        known = used if unknown_counts else used[used[column].notna()]
        if known[column].nunique() < 2:
            continue
        parts = []
        for value, group in known.groupby(column, sort=True):
            runs_of = [f"{label} {describe_seeds(g['seed'])}" for label, g in group.groupby("label", sort=False)]
            parts.append(f"{' and '.join(runs_of)} {describe(value)}")
        notes[note] = "; ".join(parts)
    return notes


def ablation_rows(scores: pd.DataFrame, runs: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per budget, task and ablation label of `scores` (our per-run scores: method, task, seed,
    env_steps, score, origin); with `runs` (analysis.runs.RunSet.runs), the CPU thread counts and platforms in
    which the two sides' runs differ."""
    rows = []
    for label in sorted(set(scores["method"])):
        parts = split_ablation(label)
        if parts is None:
            continue
        base = parts[0]
        for budget in BUDGETS:
            for task in TASKS:
                at = scores[(scores["env_steps"] == budget) & (scores["task"] == task)]
                abl, ref = (at[at["method"] == m].set_index("seed")["score"] for m in (label, base))
                if abl.empty:
                    continue
                seeds = sorted(set(abl.index) & set(ref.index))
                row = {"env_steps": budget, "task": task, "ablation": label, "base": base,
                       "seeds": ";".join(str(s) for s in seeds), "n": len(seeds),
                       "ablation_mean": abl.loc[seeds].mean() if seeds else abl.mean(),
                       "base_mean": ref.loc[seeds].mean() if seeds else np.nan,
                       "difference": np.nan, "ci_low": np.nan, "ci_high": np.nan,
                       "base_all_mean": ref.mean() if len(ref) else np.nan,
                       "base_all_sd": ref.std(ddof=1) if len(ref) > 1 else np.nan, "base_all_n": len(ref),
                       "within_base_sd": pd.NA, "note": "", "threads_note": "", "platforms_note": ""}
                if not seeds:
                    row["note"] = (f"no {base} run" if ref.empty else
                                   f"no common seed ({label}: {', '.join(map(str, abl.index))}; "
                                   f"{base}: {', '.join(map(str, ref.index))})")
                else:
                    row["difference"] = row["base_mean"] - row["ablation_mean"]
                    if len(ref) > 1:
                        row["within_base_sd"] = bool(abs(row["difference"]) <= row["base_all_sd"])
                    if supports_interval(len(seeds)):
                        row["ci_low"], row["ci_high"] = difference_interval(ref.loc[seeds], abl.loc[seeds],
                                                                            paired=True)
                    else:
                        row["note"] = no_interval_why(len(seeds))
                    if runs is not None:
                        origins = at.set_index("seed").groupby("method")["origin"]
                        sides = [(m, origins.get_group(m).loc[seeds]) for m in (label, base)]
                        row.update(compute_differences(sides, runs))
                rows.append(row)
    return pd.DataFrame(rows, columns=COLUMNS)


def _num(x: float) -> str:
    """A return to the unit: the seeds of one cell differ by tens to hundreds, so tenths would be noise."""
    return "-" if pd.isna(x) else f"{x:.0f}"


def _spread(r) -> str:
    if not r.base_all_n:
        return "-"
    sd = f" ± {r.base_all_sd:.0f}" if not pd.isna(r.base_all_sd) else ""
    return f"{r.base_all_mean:.0f}{sd} (n={r.base_all_n})"


def overrides_text(overrides: list[str]) -> str:
    """What an ablation sets, and the settings it leaves out (`~agent.<field>`: ones it makes dead)."""
    sets = ", ".join(f"`{o}`" for o in overrides if not o.startswith("~"))
    left_out = [o.removeprefix("~agent.") for o in overrides if o.startswith("~")]
    return sets + (f"; leaves out {', '.join(left_out)}" if left_out else "")


def render_md(rows: pd.DataFrame) -> str:
    md = ["# Ablations: each beside its base method", "",
          "Generated by `python -m analysis.table` from the run records; do not edit by hand.", "",
          "Each ablation run beside its base method like with like: on the same task, budget and seeds. "
          "'Base, same seeds' is the base's mean over the seeds the ablation has; 'Base, all seeds' is its mean ± "
          "sd over all its seeds, the spread any difference must be read against. The difference is base - "
          f"ablation on the common seeds ({DIFFERENCE_SIGN}). The rule of every results page: an interval is shown "
          f"only where each side has at least {MIN_SEEDS} seeds (here the 95% {PAIRED_METHOD} of the per-seed "
          "differences: both sides ran the same seeds; its measured coverage: `results/claims.md`); below that, no "
          "interval. A difference no larger than the base's own seed sd is marked: the base's seeds differ among "
          "themselves by as much. Scores as in Table 1. "
          "'Sets': the agent settings the ablation overrides on its base; what each therefore removes (the no-FDM "
          "ablation removes three things at once: the FDM term, curiosity, and the official code's 0.2 CURL weight, "
          "its contrast becoming CURL's at weight 1): `docs/presets.md` (the ablations).", ""]
    if rows.empty:
        return "\n".join(md + ["No finished ablation run yet.", ""])
    md += ["| Env steps | Task | Ablation | Sets | Base | Seeds | Ablation | Base, same seeds | Base, all seeds | "
           "Difference | Note |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows.itertuples():
        diff = _num(r.difference)
        if not pd.isna(r.ci_low):
            diff += f" [{r.ci_low:.0f}, {r.ci_high:.0f}]"
        note = [r.note] if r.note else []
        if not pd.isna(r.within_base_sd) and r.within_base_sd:
            note.append(f"difference within the base's seed sd ({r.base_all_sd:.0f})")
        sets = overrides_text(ablation_overrides(split_ablation(r.ablation)[1]))
        md.append(f"| {budget_label(r.env_steps)} | {r.task} | {r.ablation} | {sets} | {r.base} | {r.seeds or '-'} | "
                  f"{_num(r.ablation_mean)} | {_num(r.base_mean)} | {_spread(r)} | {diff} | {'; '.join(note)} |")
    mixed = [(r, name, getattr(r, note)) for r in rows.itertuples() for _, name, *_, note in COMPUTE
             if getattr(r, note)]
    if mixed:
        md += ["", "## Rows whose two sides trained at different CPU thread counts or on different CPU platforms", "",
               f"{MIXED_COMPUTE_WHY}, so the two sides of these rows also differ in their summation order, beside "
               "the ablation itself.", ""]
        md += [f"- {budget_label(r.env_steps)} / {r.task} / {r.ablation} against {r.base}: {name}: {text}"
               for r, name, text in mixed]
    return "\n".join(md) + "\n"


def report(scores: pd.DataFrame, runs: pd.DataFrame, out: Path) -> list[Path]:
    rows = ablation_rows(scores, runs)
    paths = [out / "ablations.md", out / "ablations.csv"]
    paths[0].write_text(render_md(rows))
    rows.to_csv(paths[1], index=False, float_format="%.4f")
    return paths

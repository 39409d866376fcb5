"""`make compare X=<method> Y=<method> [TASKS=...] [BUDGET=...] [RELATION=beats|matches]`: the ledger's row for
any two methods with committed runs, under the same rule (analysis.verdict), as a page of its own.

Per task and budget: each side's seeds, the statistic (X - Y for "beats", X - 0.9 Y for "matches"), its 95%
interval, P(X > Y) and a verdict under the pages' interval rule, the seeds per side that would decide it, and,
where the paper's Table 1 prints both methods, the paper's own numbers under the same rule. With all six tasks
selected, a row of the six-task mean at each budget too. Where X and Y are one agent (a base and its ablation,
or two ablations), both are read on the seeds both have and paired.

Writes results/compare/<X>-vs-<Y>.md and .csv; `make table` rewrites every page there from the committed runs
with the page's own X, Y, tasks, budgets and relation (read back from its csv). A method with no finished run
in the selection, an unknown task or budget, is refused in one line (exit 2) before anything is written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from analysis import (
    BUDGETS,
    OWN_PROTOCOL_AGENTS,
    PAPER_COLUMN_OF,
    TASKS,
    claims,
    coverage,
    reference_dir,
    stats,
    verdict,
)
from analysis.collect import load_paper, paper_cell
from analysis.runs import load_runs, scores_at_budget
from ccfdm.harness.benchmark import budget_label

PAGES = Path("compare")  # under the results directory
COLUMNS = [c for c in claims.COLUMNS if c not in ("claim", "preset", "scope")]  # the ledger's row, of one pair


class BadInput(ValueError):
    """One line naming the field at fault."""


def page_name(x: str, y: str) -> str:
    return f"{x}-vs-{y}"


def command(x: str, y: str, tasks: list[str], budgets: list[int], relation: str) -> str:
    """The `make compare` line that writes the page (defaults left out)."""
    words = [f"make compare X={x} Y={y}"]
    if list(tasks) != list(TASKS):
        words.append(f"TASKS={','.join(tasks)}")
    if list(budgets) != list(BUDGETS):
        words.append(f"BUDGET={budget_label(budgets[0])}")
    if relation != "beats":
        words.append(f"RELATION={relation}")
    return " ".join(words)


def parse_budget(text: str) -> int:
    """'100k', '100000' -> 100000; a budget that is not one of Table 1's is refused."""
    value = text.strip().lower()
    try:
        steps = int(float(value[:-1]) * 1000) if value.endswith("k") else int(value)
    except ValueError:
        steps = None
    if steps not in BUDGETS:
        raise BadInput(f"BUDGET: {text!r} is not a Table 1 budget ({', '.join(budget_label(b) for b in BUDGETS)})")
    return steps


def parse_tasks(text: str | None) -> list[str]:
    if not text:
        return list(TASKS)
    tasks = [t for t in text.replace(",", " ").split() if t]
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise BadInput(f"TASKS: unknown task {unknown[0]!r} (the paper's tasks: {', '.join(TASKS)})")
    return [t for t in TASKS if t in tasks]  # the paper's order


def all_scores(runs: list[Path]) -> pd.DataFrame:
    """Every finished run's score at each Table 1 budget it reached: method, task, env_steps, seed, score."""
    runset = load_runs(runs)
    return pd.concat([scores_at_budget(runset, b)[0] for b in BUDGETS], ignore_index=True)


def check_sides(scores: pd.DataFrame, x: str, y: str, tasks: list[str], budgets: list[int]) -> None:
    """Both sides are methods with finished runs in the selection, and different."""
    for field, label in (("X", x), ("Y", y)):
        if not label:
            raise BadInput(f"{field}: name a method (make compare X=<method> Y=<method>)")
        if label.partition("+")[0] in OWN_PROTOCOL_AGENTS:
            raise BadInput(f"{field}: {label} runs on a protocol of its own and is set beside its published curves, "
                           "not compared under this suite's protocol")
        mine = scores[scores["method"] == label]
        if mine.empty:
            with_runs = sorted(set(scores["method"]) - set(OWN_PROTOCOL_AGENTS))
            raise BadInput(f"{field}: no finished run of {label!r} (methods with runs: {', '.join(with_runs)})")
        if mine[mine["task"].isin(tasks) & mine["env_steps"].isin(budgets)].empty:
            where = ", ".join(tasks) + " at " + "/".join(budget_label(b) for b in budgets)
            raise BadInput(f"{field}: no finished run of {label} on {where}")
    if x == y:
        raise BadInput(f"Y: {y} is X itself")


def comparison(scores: pd.DataFrame, paper: pd.DataFrame, x: str, y: str, tasks: list[str], budgets: list[int],
               relation: str = "beats") -> pd.DataFrame:
    """The page's rows: per budget, each task, then the six-task mean where all six are selected."""
    paired = x.partition("+")[0] == y.partition("+")[0]  # one agent on the same seeds
    columns = [PAPER_COLUMN_OF.get(label) if "+" not in label else None for label in (x, y)]
    rows = []
    for budget in budgets:
        head = {"x": x, "y": y, "relation": relation, "paired": paired, "env_steps": budget}
        # the paper's (mean, sd) per task of each side, where its Table 1 has both methods
        papers = [[paper_cell(paper, c, t, budget) for t in tasks] if None not in columns else [] for c in columns]
        for i, task in enumerate(tasks):
            xs, ys = claims.side_scores(scores, x, task, budget), claims.side_scores(scores, y, task, budget)
            paper_x, paper_y = (p[i] if p else () for p in papers)
            rows.append({**head, "task": task, **claims.comparison_row(xs, ys, relation, paired, paper_x, paper_y)})
        if list(tasks) == list(TASKS) and not paired:
            xs = [claims.side_scores(scores, x, t, budget) for t in TASKS]
            ys = [claims.side_scores(scores, y, t, budget) for t in TASKS]
            rows.append({**head, "task": claims.AGGREGATE_TASK, **claims.aggregate_row(xs, ys, relation, *papers)})
    return pd.DataFrame(rows, columns=COLUMNS)


def render_md(rows: pd.DataFrame, x: str, y: str, tasks: list[str], budgets: list[int], relation: str,
              coverage_text: str) -> str:
    cells = rows[rows["task"] != claims.AGGREGATE_TASK]
    count = verdict.counts(cells.loc[cells["verdict"] != "untested", "verdict"], len(cells))
    rule = (f"The rule (analysis/verdict.py, as in `results/claims.md`): the statistic is {verdict.RELATION_RULE}. "
            f"A cell is **untested** where a side has no finished run; **undecided** where a side has fewer than "
            f"{stats.MIN_SEEDS} seeds or where the 95% interval of the statistic holds 0 "
            f"({stats.DIFFERENCE_METHOD} of independent seeds; the {stats.PAIRED_METHOD} of the per-seed "
            f"differences where X and Y are one agent on the same seeds; the {stats.AGGREGATE_METHOD} for the "
            f"six-task mean); **supported** where it lies above 0, **contradicted** where it lies below. "
            f"{stats.DIFFERENCE_SIGN}.")
    how = "paired, on the seeds both have" if rows["paired"].any() else "independent seeds"
    claim = "X matches Y (reaches 90% of its score)" if relation == "matches" else "X beats Y"
    md = [f"# {x} against {y}", "",
          f"Generated by `{command(x, y, tasks, budgets, relation)}` from the run records (`make table` "
          "rewrites it); do not edit by hand.", "", rule, "", coverage_text, "", verdict.POWER_RULE, "",
          claims.PAPER_RULE, "",
          f"The claim tested: {claim}. X = `{x}`, Y = `{y}` ({how}); returns at exactly each budget, as in "
          f"Table 1. Over the "
          f"{len(cells)} task x budget cells: {verdict.counts_text(count, len(cells))}.", "",
          ] + claims.evidence_table(rows, relation, sides=False)
    return "\n".join(md) + "\n"


def write(scores: pd.DataFrame, paper: pd.DataFrame, x: str, y: str, tasks: list[str], budgets: list[int],
          relation: str, out: Path, coverage_text: str) -> list[Path]:
    rows = comparison(scores, paper, x, y, tasks, budgets, relation)
    folder = out / PAGES
    folder.mkdir(parents=True, exist_ok=True)
    md, csv = folder / f"{page_name(x, y)}.md", folder / f"{page_name(x, y)}.csv"
    md.write_text(render_md(rows, x, y, tasks, budgets, relation, coverage_text))
    rows.to_csv(csv, index=False, float_format="%.4f")
    return [md, csv]


def rewrite_pages(scores: pd.DataFrame, paper: pd.DataFrame, out: Path, coverage_text: str) -> list[Path]:
    """Every page under out/compare again, with its own X, Y, tasks, budgets and relation (`make table`)."""
    paths = []
    for csv in sorted((out / PAGES).glob("*.csv")):
        old = pd.read_csv(csv)
        if old.empty:
            continue
        tasks = [t for t in TASKS if t in set(old["task"])]
        budgets = [b for b in BUDGETS if b in set(old["env_steps"])]
        paths += write(scores, paper, old["x"].iloc[0], old["y"].iloc[0], tasks, budgets, old["relation"].iloc[0],
                       out, coverage_text)
    return paths


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m analysis.compare", description=__doc__.split("\n")[0])
    parser.add_argument("x", nargs="?", default="", metavar="X", help="the method under study, e.g. ccfdm_code")
    parser.add_argument("y", nargs="?", default="", metavar="Y", help="the method it is compared with, e.g. curl")
    parser.add_argument("--tasks", default="", help="tasks, comma- or space-separated (default: the paper's six)")
    parser.add_argument("--budget", default="", help="one Table 1 budget, e.g. 100k (default: both)")
    parser.add_argument("--relation", default="beats", help="beats (X - Y) or matches (X - 0.9 Y)")
    parser.add_argument("--runs", nargs="+", type=Path, default=[Path("results/runs")], metavar="ROOT")
    parser.add_argument("--out", type=Path, default=Path("results"), metavar="DIR")
    parser.add_argument("--paper", type=Path, default=None, metavar="FILE")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        if args.relation not in verdict.RELATIONS:
            raise BadInput(f"RELATION: {args.relation!r} is not one of {', '.join(verdict.RELATIONS)}")
        tasks = parse_tasks(args.tasks)
        budgets = [parse_budget(args.budget)] if args.budget else list(BUDGETS)
        for root in args.runs:
            if not root.is_dir():
                raise BadInput(f"--runs: no such directory: {root}")
        if args.out.exists() and not args.out.is_dir():
            raise BadInput(f"--out: {args.out} is a file, not a directory")
        paper_path = args.paper or reference_dir() / "paper_table1.csv"
        if not paper_path.is_file():
            raise BadInput(f"--paper: no such file: {paper_path}")
        scores = all_scores(args.runs)
        check_sides(scores, args.x, args.y, tasks, budgets)
    except BadInput as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    coverage_text = coverage.summary_text(coverage.record())
    paths = write(scores, load_paper(paper_path), args.x, args.y, tasks, budgets, args.relation, args.out,
                  coverage_text)
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

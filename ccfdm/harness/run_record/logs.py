"""The CSV records of a run (eval.csv, train.csv; their writer: ccfdm.harness.run_record.record.CSVLog) and their
readers: eval.csv validated, any record CSV as text. Standard library only."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from ccfdm.harness.run_record.layout import EVAL_NAME

EVAL_FIELDS = ["env_step", "agent_step", "mean_return", "std_return", "episode_returns", "wall_time_s"]


NUMERIC_EVAL_FIELDS = ("env_step", "agent_step", "mean_return", "std_return", "wall_time_s")


class EvalFormatError(ValueError):
    """An eval.csv that cannot be trusted (truncated, missing columns, non-numeric, duplicates)."""


def read_eval(path: Path) -> list[dict]:
    """eval.csv, validated: one dict per evaluation (numbers as float, env_step and agent_step as int,
    episode_returns as a list), strictly increasing env_step, each mean the mean of its episodes.
    EvalFormatError names the first problem."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            header = reader.fieldnames or []
            raw = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise EvalFormatError(f"eval.csv unreadable: {str(err).strip()}") from None
    missing = [c for c in EVAL_FIELDS if c not in header]
    if missing:
        raise EvalFormatError(f"eval.csv missing column(s): {', '.join(missing)}")
    rows = []
    for line, r in enumerate(raw, 2):  # line 1 is the header
        row = {}
        for col in NUMERIC_EVAL_FIELDS:
            try:
                value = float(r[col])
            except (TypeError, ValueError):
                value = math.nan
            if not math.isfinite(value):  # a truncated last line leaves the trailing columns empty
                raise EvalFormatError(f"eval.csv column '{col}' empty or non-numeric at line {line} (truncated?)")
            row[col] = value
        if row["env_step"] != round(row["env_step"]):
            raise EvalFormatError("eval.csv column 'env_step' has non-integer values")
        row["env_step"], row["agent_step"] = int(row["env_step"]), int(row["agent_step"])
        text = r.get("episode_returns")
        if not isinstance(text, str) or not text.strip():
            raise EvalFormatError(f"eval.csv column 'episode_returns' empty at line {line}")
        try:
            episodes = [float(v) for v in text.split(";")]
        except ValueError:
            raise EvalFormatError(f"eval.csv column 'episode_returns' non-numeric at line {line}") from None
        mean = sum(episodes) / len(episodes)
        if not math.isclose(mean, row["mean_return"], abs_tol=max(1.0, 1e-3 * abs(row["mean_return"]))):
            raise EvalFormatError(f"eval.csv line {line}: mean_return {row['mean_return']:g} != mean of "
                                  f"episode_returns {mean:g}")
        row["episode_returns"] = episodes
        rows.append(row)
    steps = [r["env_step"] for r in rows]
    duplicates = sorted({s for s in steps if steps.count(s) > 1})
    if duplicates:
        raise EvalFormatError(f"eval.csv duplicate env_step rows: {duplicates}")
    if steps != sorted(steps):
        raise EvalFormatError("eval.csv column 'env_step' is not increasing")
    return rows


def read_rows(path: Path) -> list[dict]:
    """A record CSV's rows as dicts of text, unvalidated ([] where there is no file): what progress views read
    (eval.csv's validated reader is `read_eval`)."""
    if not Path(path).is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def eval_returns(run_dir: Path) -> dict[int, float]:
    """env_step -> mean_return of a run's eval.csv ({} where there is none yet)."""
    path = Path(run_dir) / EVAL_NAME
    return {r["env_step"]: r["mean_return"] for r in read_eval(path)} if path.is_file() else {}

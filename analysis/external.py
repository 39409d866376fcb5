"""Import published learning curves in the DrQ-v2 CSV format.

The DrQ-v2 repository ships `curves/dmc_<task>.csv` with columns
`,agent,task,seed,frame,episode_reward,hour`: one row per evaluation (mean over its evaluation
episodes), `frame` = environment steps including action repeat, comparable to our env_step.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis.runs import SCORE_COLUMNS

REQUIRED_COLUMNS = ("agent", "task", "seed", "frame", "episode_reward")
# The protocols of the published curves the suite ships, by agent name. They are not this suite's (the PlaNet
# protocol of CURL, DrQ and CCFDM: per-task action repeat, SAC, an update every agent step after 1000 seed steps:
# 11.5k updates per 100k env steps on cartpole_swingup, 24k on reacher_easy), so the pages show them as a
# reference, never inside a comparison of methods.
PROTOCOLS = {
    "DrQ-v2": "another protocol: action repeat 2 on every task, DDPG with 3-step returns, an update every 2 agent "
              "steps after 2000 seed steps (24k updates per 100k env steps)",
}
# Our runs of an agent on DrQ-v2's protocol (agent=drqv2) sit beside these curves, labelled `<method> (ours)`.
OURS_SUFFIX = " (ours)"
PROTOCOLS["drqv2" + OURS_SUFFIX] = "this suite's drqv2 runs, on DrQ-v2's protocol: " + PROTOCOLS["DrQ-v2"].partition(
    ": ")[2]


# The published curves that this suite's runs of an agent on their protocol are checked against (our label ->
# the published agent): the harness run beside the seeds of the method's own code.
PUBLISHED_COUNTERPART = {"drqv2" + OURS_SUFFIX: "DrQ-v2"}
PUBLISHED_CHECK_COLUMNS = ["env_steps", "task", "label", "seed", "score", "published", "n_published",
                           "published_mean", "published_std", "published_min", "published_max", "published_below",
                           "placement"]
SPREAD_RULE = ("A run falls within the published seeds' spread when it scores between the lowest and the highest "
               "published seed at that budget. The range of n seeds holds a new seed of the same distribution with "
               "probability (n - 1)/(n + 1) (9/11 for 10), so a run outside it is unusual for that method, and one "
               "inside it agrees with the published runs without proving the two the same; the rank (how many "
               "published seeds score below it) says where in the spread it falls.")


def protocol_of(agent: str) -> str:
    """The protocol of a published curve's agent, in words; curves of an agent not listed are marked unknown."""
    return PROTOCOLS.get(agent, "another protocol (not recorded for this agent)")


# dm_control domain/task names that DrQ-v2 spells differently from the paper.
TASK_ALIASES = {"cup_catch": "ball_in_cup_catch"}


def default_files(reference_dir: Path) -> list[Path]:
    """The DrQ-v2 curves shipped under results/reference/drqv2_curves/."""
    return sorted((Path(reference_dir) / "drqv2_curves").glob("dmc_*.csv"))


def load_external(files: list[Path]) -> pd.DataFrame:
    """Tidy curves: source, method, task, seed, env_step, score (method = the file's agent name).

    Raises ValueError naming the file and the column when a file is not in the DrQ-v2 format.
    """
    frames = []
    for path in files:
        path = Path(path)
        try:
            df = pd.read_csv(path)
        except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as err:
            raise ValueError(f"external file {path}: unreadable ({err})") from None
        missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
        if missing:
            raise ValueError(f"external file {path}: missing column(s) {', '.join(missing)}")
        for col in ("seed", "frame", "episode_reward"):
            values = pd.to_numeric(df[col], errors="coerce")
            if values.isna().any():
                raise ValueError(f"external file {path}: column '{col}' has empty or non-numeric values")
            df[col] = values
        if df.duplicated(["agent", "task", "seed", "frame"]).any():
            raise ValueError(f"external file {path}: duplicate (agent, task, seed, frame) rows")
        frames.append(pd.DataFrame({
            "source": f"external:{path.name}",
            "method": df["agent"].astype(str),
            "task": df["task"].astype(str).replace(TASK_ALIASES),
            "seed": df["seed"].astype(int),
            "env_step": df["frame"].astype(int),
            "score": df["episode_reward"].astype(float),
        }))
    if not frames:
        return pd.DataFrame(columns=["source", "method", "task", "seed", "env_step", "score"])
    return pd.concat(frames, ignore_index=True)


def external_scores_at_budget(curves: pd.DataFrame, budget: int) -> pd.DataFrame:
    """Per-seed scores at `budget`: the last evaluation at or before it.

    A seed whose curve never reaches `budget` is left out (its last eval would be read early).
    Returns SCORE_COLUMNS, with read_at_env_step the step actually read.
    """
    if curves.empty:
        return pd.DataFrame(columns=SCORE_COLUMNS)
    keys = ["source", "method", "task", "seed"]
    reaches = curves.groupby(keys)["env_step"].transform("max") >= budget
    upto = curves[reaches & (curves["env_step"] <= budget)]
    last = upto.sort_values("env_step").groupby(keys, as_index=False).tail(1)
    out = pd.DataFrame({
        "source": last["source"],
        "method": last["method"],
        "task": last["task"],
        "seed": last["seed"],
        "env_steps": budget,
        "read_at_env_step": last["env_step"],
        "score": last["score"],
        "origin": last["source"].str.removeprefix("external:"),
    }, columns=SCORE_COLUMNS)
    return out.sort_values(["task", "method", "seed"]).reset_index(drop=True)


def against_published(scores: pd.DataFrame) -> pd.DataFrame:
    """Each seed of this suite's runs on a published protocol (PUBLISHED_COUNTERPART), per task and budget, placed
    among the published seeds of that protocol read at the same budget (SPREAD_RULE): the published seeds' n,
    mean, sample std, min and max, how many of them score below ours, and the placement ("below", "within" or
    "above" their range). `scores`: SCORE_COLUMNS rows of the published curves and of our own-protocol runs (the
    collected `ext`); a task or budget without both sides gives no row."""
    rows = []
    for label, published in PUBLISHED_COUNTERPART.items():
        ours = scores[scores["method"] == label]
        for (budget, task), mine in ours.groupby(["env_steps", "task"], sort=True):
            theirs = scores.loc[(scores["method"] == published) & (scores["env_steps"] == budget)
                                & (scores["task"] == task), "score"].to_numpy(float)
            if not len(theirs):
                continue
            for seed, score in mine.sort_values("seed")[["seed", "score"]].itertuples(index=False):
                placement = ("below" if score < theirs.min() else "above" if score > theirs.max() else "within")
                rows.append([int(budget), task, label, int(seed), float(score), published, len(theirs),
                             float(theirs.mean()), float(theirs.std(ddof=1)) if len(theirs) > 1 else float("nan"),
                             float(theirs.min()), float(theirs.max()), int((theirs < score).sum()), placement])
    return pd.DataFrame(rows, columns=PUBLISHED_CHECK_COLUMNS)


def describe_placement(row) -> str:
    """One check of `against_published` in words, e.g. "drqv2 (ours) seed 1: 700, within the range of the 10
    published DrQ-v2 seeds (168 to 824; mean 626 ± 268); 3 of them score below it"."""
    return (f"{row.label} seed {row.seed}: {row.score:.0f}, {row.placement} the range of the {row.n_published} "
            f"published {row.published} seeds ({row.published_min:.0f} to {row.published_max:.0f}; mean "
            f"{row.published_mean:.0f} ± {row.published_std:.0f}); {row.published_below} of them score below it")

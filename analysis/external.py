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

"""Import published learning curves in the DrQ-v2 CSV format.

The DrQ-v2 repository ships `curves/dmc_<task>.csv` with columns
`,agent,task,seed,frame,episode_reward,hour`: one row per evaluation (mean over its evaluation
episodes), `frame` = environment steps including action repeat, comparable to our env_step.
"""

from __future__ import annotations

import functools
from collections import Counter
from pathlib import Path
from typing import NamedTuple

import pandas as pd

from analysis import TASKS
from analysis.runs import SCORE_COLUMNS
from ccfdm.harness.benchmark import budget_label
from ccfdm.harness.method_labels import preset_agent

REQUIRED_COLUMNS = ("agent", "task", "seed", "frame", "episode_reward")

DRQV2 = "DrQ-v2"  # the agent name of DrQ-v2's published curves (their `agent` column)
# The published curves that this suite's runs of an agent on their protocol are checked against (our agent ->
# the published agent): the harness run beside the seeds of the method's own code.
PUBLISHED_COUNTERPART = {"drqv2": DRQV2}
# The replay of each published protocol, in transitions (DrQ-v2: cfgs/config.yaml `replay_buffer_size`; its
# quadruped_run alone takes 100k). This suite's replay holds train.replay_capacity slots; a run that writes more
# overwrites frames the published runs kept.
PUBLISHED_REPLAY_CAPACITY = {DRQV2: 1_000_000}
OURS_MARK = " (ours, "  # our runs on a published protocol: `<method> (ours, <protocol tag>[; <replay>])`
UPDATES_OVER_ENV_STEPS = 100_000  # the protocol text counts the updates of this many env steps


class Protocol(NamedTuple):
    """A published protocol in words: `tag` in every label of a run on it, `text` in the notes."""
    tag: str
    text: str


def per_task(values: dict[str, str], every: str = "") -> str:
    """One setting over the tasks: the value most tasks have (with `every` where all have it), then each other
    value with its tasks, e.g. '3-step returns at batch 256 (walker_walk: 1-step returns at batch 512)'."""
    common = Counter(values.values()).most_common(1)[0][0]
    others: dict[str, list[str]] = {}
    for task, value in values.items():
        if value != common:
            others.setdefault(value, []).append(task)
    if not others:
        return common + every
    return common + " (" + "; ".join(f"{', '.join(tasks)}: {value}" for value, tasks in others.items()) + ")"


@functools.cache
def drqv2_protocol() -> Protocol:
    """DrQ-v2's protocol on the table's tasks, read from the drqv2 agent's config (its by_task mappings), which
    holds DrQ-v2's own settings (cfgs/config.yaml, cfgs/task/*.yaml), so the text cannot drift from the runs."""
    presets = {task: preset_agent("drqv2", None, task) for task in TASKS}
    repeat = {task: f"action repeat {a['action_repeat']}" for task, a in presets.items()}
    returns = {task: f"{a['nstep']}-step returns at batch {a['batch_size']}" for task, a in presets.items()}
    updates = {task: f"an update every {a['update_every_steps']} agent steps after {a['num_expl_steps']} seed steps"
               for task, a in presets.items()}
    per_budget = {task: budget_label((-(-UPDATES_OVER_ENV_STEPS // a["action_repeat"]) - a["num_expl_steps"])
                                     // a["update_every_steps"]) for task, a in presets.items()}
    return Protocol(tag=f"{DRQV2}'s protocol: {per_task(repeat)}, DDPG",
                    text=f"{per_task(repeat, ' on every task')}, DDPG with {per_task(returns)}, {per_task(updates)} "
                         f"({per_task(per_budget)} updates per {budget_label(UPDATES_OVER_ENV_STEPS)} env steps)")


# The protocols of the published curves the suite ships, by agent name. They are not this suite's (the PlaNet
# protocol of CURL, DrQ and CCFDM: per-task action repeat, SAC, an update every agent step after 1000 seed steps:
# 11.5k updates per 100k env steps on cartpole_swingup, 24k on reacher_easy), so the pages show them as a
# reference, never inside a comparison of methods.
PUBLISHED_PROTOCOLS = {DRQV2: drqv2_protocol}


def published_protocol(agent: str) -> Protocol | None:
    """The protocol a published curve's agent ran; None where it is not recorded."""
    return PUBLISHED_PROTOCOLS[agent]() if agent in PUBLISHED_PROTOCOLS else None


def protocol_of(agent: str) -> str:
    """The protocol of a published curve's agent, in words; curves of an agent not listed are marked unknown."""
    protocol = published_protocol(agent)
    return f"another protocol: {protocol.text}" if protocol else "another protocol (not recorded for this agent)"


def published_label(agent: str) -> str:
    """A published curve's column and legend label: its agent and its protocol's tag, e.g. "DrQ-v2 (published,
    DrQ-v2's protocol: action repeat 2, DDPG)"; the agent alone where its protocol is not recorded."""
    protocol = published_protocol(agent)
    return f"{agent} (published, {protocol.tag})" if protocol else agent


def counterpart(method: str) -> str | None:
    """The published agent whose protocol our label `method` (`<agent>[+...]`) runs on; None for none."""
    return PUBLISHED_COUNTERPART.get(method.partition("+")[0])


def count_text(n: int) -> str:
    """1000000 -> '1M', 100000 -> '100k'."""
    return f"{n // 1_000_000}M" if n and n % 1_000_000 == 0 else budget_label(n)


def smaller_replay(method: str, replay_capacity: int | None, replay_slots_needed: int | None) -> int | None:
    """The replay capacity of our run of `method` on a published protocol where it kept fewer frames than that
    protocol's replay would have (it overwrote frames: fewer slots than the run writes, and fewer than the published
    replay holds); None where it kept as many, or the run's config does not say."""
    published = PUBLISHED_REPLAY_CAPACITY.get(counterpart(method))
    if None in (published, replay_capacity, replay_slots_needed):
        return None
    return replay_capacity if replay_capacity < min(replay_slots_needed, published) else None


def _replay_text(method: str, replay_capacity: int) -> str:
    """E.g. 'replay 100k slots, not DrQ-v2's 1M'."""
    published = counterpart(method)
    return (f"replay {count_text(replay_capacity)} slots, not {published}'s "
            f"{count_text(PUBLISHED_REPLAY_CAPACITY[published])}")


def ours_label(method: str, smaller_replay_capacity: int | None = None) -> str:
    """The label of this suite's runs of `method` on a published protocol, e.g. "drqv2 (ours, DrQ-v2's protocol:
    action repeat 2, DDPG)", and "drqv2 (ours, DrQ-v2's protocol: action repeat 2, DDPG; replay 100k slots, not
    DrQ-v2's 1M)" for runs whose replay kept fewer frames (`smaller_replay`)."""
    protocol = published_protocol(counterpart(method) or "")
    tag = protocol.tag if protocol else "a protocol of its own"
    replay = f"; {_replay_text(method, smaller_replay_capacity)}" if smaller_replay_capacity else ""
    return f"{method}{OURS_MARK}{tag}{replay})"


def ours_method(label: str) -> str | None:
    """The method of a label that `ours_label` made; None for any other label."""
    return label.partition(OURS_MARK)[0] if OURS_MARK in label else None


def ours_protocol(method: str, smaller_replay_capacity: int | None = None) -> str:
    """The protocol of this suite's runs of `method` on a published protocol, in words (the notes)."""
    published = counterpart(method)
    protocol = published_protocol(published or "")
    if protocol is None:
        return f"this suite's {method} runs, on a protocol of its own (not recorded)"
    replay = (f" but with a smaller replay ({_replay_text(method, smaller_replay_capacity)}: the run overwrote "
              f"frames that {published}'s replay keeps)" if smaller_replay_capacity else "")
    return f"this suite's {method} runs, on {published}'s protocol{replay}: {protocol.text}"


PUBLISHED_CHECK_COLUMNS = ["env_steps", "task", "label", "seed", "score", "published", "n_published",
                           "published_mean", "published_std", "published_min", "published_max", "published_below",
                           "placement"]
SPREAD_RULE = ("A run falls within the published seeds' spread when it scores between the lowest and the highest "
               "published seed at that budget. The range of n seeds holds a new seed of the same distribution with "
               "probability (n - 1)/(n + 1) (9/11 for 10), so a run outside it is unusual for that method, and one "
               "inside it agrees with the published runs without proving the two the same; the rank (how many "
               "published seeds score below it) says where in the spread it falls.")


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
    """Each seed of this suite's runs on a published protocol (PUBLISHED_COUNTERPART), per task, budget and label
    (`ours_label`), placed among the published seeds of that protocol read at the same budget (SPREAD_RULE): the
    published seeds' n, mean, sample std, min and max, how many of them score below ours, and the placement
    ("below", "within" or "above" their range). `scores`: SCORE_COLUMNS rows of the published curves and of our
    own-protocol runs (the collected `ext`); a task or budget without both sides gives no row."""
    rows = []
    for agent, published in PUBLISHED_COUNTERPART.items():
        ours = scores[scores["method"].map(ours_method) == agent]
        for (budget, task, label), mine in ours.groupby(["env_steps", "task", "method"], sort=True):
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
    """One check of `against_published` in words, e.g. "drqv2 (ours, DrQ-v2's protocol: action repeat 2, DDPG) seed
    1: 700, within the range of the 10 published DrQ-v2 seeds (168 to 824; mean 626 ± 268); 3 of them score below
    it"."""
    return (f"{row.label} seed {row.seed}: {row.score:.0f}, {row.placement} the range of the {row.n_published} "
            f"published {row.published} seeds ({row.published_min:.0f} to {row.published_max:.0f}; mean "
            f"{row.published_mean:.0f} ± {row.published_std:.0f}); {row.published_below} of them score below it")

"""The benchmark protocol as the published methods ran it (see README, "Protocol").

One place for the per-task facts: action repeat (CURL / RAD / CCFDM / DrQ settings) and the
six tasks of the CCFDM paper's Table 1.
"""

# Action repeat per task (PlaNet / CURL / CCFDM protocol). Scores count env (physics) steps,
# i.e. agent steps x action repeat.
PAPER_ACTION_REPEAT = {
    "cartpole_swingup": 8,
    "reacher_easy": 4,
    "cheetah_run": 4,
    "ball_in_cup_catch": 4,
    "finger_spin": 2,
    "walker_walk": 2,
}
PAPER_TASKS = tuple(PAPER_ACTION_REPEAT)

# dm_control episodes are 1000 physics steps; time-limit ends are not terminal.
EPISODE_ENV_STEPS = 1000

# The evaluation environment's seed is the run's seed plus this: a task RNG stream of its own.
EVAL_SEED_OFFSET = 1_000_000


def action_repeat_for(task: str) -> int:
    """The protocol's action repeat for `task`; other tasks must set `action_repeat=` explicitly."""
    try:
        return PAPER_ACTION_REPEAT[task]
    except KeyError:
        raise ValueError(
            f"action_repeat: task {task!r} has no protocol default (known: "
            f"{', '.join(PAPER_TASKS)}); pass action_repeat=<n> on the command line"
        ) from None


def split_task(task: str) -> tuple[str, str]:
    """'ball_in_cup_catch' -> ('ball_in_cup', 'catch'): the domain is the longest known prefix."""
    from ccfdm.envs import import_suite

    suite = import_suite()
    for domain, task_name in suite.ALL_TASKS:
        if f"{domain}_{task_name}" == task:
            return domain, task_name
    valid = sorted(f"{d}_{t}" for d, t in suite.ALL_TASKS)
    raise ValueError(f"task: unknown dm_control task {task!r}; valid tasks: {', '.join(valid)}")


"""The benchmark protocol as the published methods ran it (docs/protocol.md).

One place for the per-task facts: action repeat (CURL / RAD / CCFDM / DrQ settings) and the
six tasks of the CCFDM paper's Table 1; the evaluation episode loop.
"""

from __future__ import annotations

from collections.abc import Callable

from ccfdm.harness.interrupts import check as check_interrupts

# Action repeat per task (PlaNet / CURL / CCFDM protocol). Scores count env (physics) steps,
# i.e. agent steps x action repeat.
# In the row order of the paper's Table 1.
PAPER_ACTION_REPEAT = {
    "finger_spin": 2,
    "cartpole_swingup": 8,
    "reacher_easy": 4,
    "cheetah_run": 4,
    "walker_walk": 2,
    "ball_in_cup_catch": 4,
}
PAPER_TASKS = tuple(PAPER_ACTION_REPEAT)
# The budgets of Table 1 (env steps), in its order: 500k first, then 100k (as the paper and CURL).
TABLE_BUDGETS = (500_000, 100_000)

# dm_control episodes are 1000 physics steps; time-limit ends are not terminal.
EPISODE_ENV_STEPS = 1000

# The evaluation environment's seed is the run's seed plus this: a task RNG stream of its own.
EVAL_SEED_OFFSET = 1_000_000


def budget_label(env_steps: int) -> str:
    """A budget as tables, run directories and study names write it: 500000 -> '500k', 1234 -> '1234', 0 -> '0'."""
    return f"{env_steps // 1000}k" if env_steps and env_steps % 1000 == 0 else str(env_steps)


def action_repeat_for(task: str, agent_repeat: int | None = None) -> int:
    """The protocol's action repeat for `task`; other tasks must set `action_repeat=` explicitly. An agent with a
    protocol of its own (DrQ-v2: 2 on every task, `agent.action_repeat`) gives `agent_repeat`, which wins."""
    if agent_repeat is not None:
        return int(agent_repeat)
    try:
        return PAPER_ACTION_REPEAT[task]
    except KeyError:
        raise ValueError(
            f"action_repeat: task {task!r} has no protocol default (known: "
            f"{', '.join(PAPER_TASKS)}); pass action_repeat=<n> on the command line"
        ) from None


def evaluate_policy(agent, env, episodes: int, before_episode: Callable[[int], None] | None = None) -> list[float]:
    """The protocol's evaluation: `episodes` whole episodes of each agent's deterministic policy,
    `agent.act(obs, eval_mode=True)` (the SAC agents: tanh of the mean, centre crop, `SACAgent.act`; DrQ-v2: its
    actor's tanh(mu) without exploration noise, `DrQV2Agent.act`), extrinsic returns. `before_episode(i)` runs
    before episode i's reset."""
    returns = []
    for i in range(episodes):
        if before_episode is not None:
            before_episode(i)
        obs, done, total = env.reset(), False, 0.0
        while not done:
            check_interrupts()  # a deferred SIGTERM / SIGINT ends the evaluation here, its row unwritten
            obs, reward, done, _ = env.step(agent.act(obs, eval_mode=True))
            total += reward
        returns.append(total)
    return returns

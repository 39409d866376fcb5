"""Fixtures: synthetic run directories in the exact format the training harness writes."""

import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
EVAL_HEADER = "env_step,agent_step,mean_return,std_return,episode_returns,wall_time_s"


def write_run(root: Path, task: str, method: str, seed: int, budget: int, scores: dict[int, float],
              status: str = "finished", fingerprint: str = "abc123", action_repeat: int = 8,
              name: str | None = None, episodes: int = 2) -> Path:
    """One run directory: meta.json and eval.csv whose eval at step s has mean return scores[s].

    Episode returns are written as mean -/+ 1 (so their mean is exactly scores[s]).
    """
    run_dir = root / (name or f"{task}/{method}/{budget}/seed_{seed}")
    run_dir.mkdir(parents=True, exist_ok=True)
    meta = {
        "task": task, "agent": method.split("+")[0], "method": method, "seed": seed, "env_steps": budget,
        "action_repeat": action_repeat, "status": status, "config_fingerprint": fingerprint,
        "commit": "0" * 40, "dirty": False, "versions": {"python": "3.11"}, "device": "cpu", "host": "test",
        "start_time": "2025-01-01T00:00:00", "end_time": "2025-01-01T01:00:00" if status == "finished" else None,
        "failure": {"type": "RuntimeError", "message": "boom"} if status == "failed" else None,
    }
    (run_dir / "meta.json").write_text(json.dumps(meta))
    lines = [EVAL_HEADER]
    for i, (step, mean) in enumerate(sorted(scores.items())):
        eps = [mean - 1.0, mean + 1.0] if episodes == 2 else [mean] * episodes
        lines.append(f"{step},{step // action_repeat},{mean},{np.std(eps)},{';'.join(str(e) for e in eps)},"
                     f"{10.0 * (i + 1)}")
    (run_dir / "eval.csv").write_text("\n".join(lines) + "\n")
    (run_dir / "config.yaml").write_text(f"task: {task}\nseed: {seed}\n")
    (run_dir / "train.csv").write_text("env_step,episode_return\n")
    return run_dir


def grid(final: float, budget: int, every: int = 10_000) -> dict[int, float]:
    """An eval grid every `every` steps up to `budget`, rising linearly to `final` at the budget."""
    return {s: final * s / budget for s in range(every, budget + 1, every)}


@pytest.fixture
def make_run():
    return write_run


@pytest.fixture
def eval_grid():
    return grid


@pytest.fixture
def repo() -> Path:
    return REPO


@pytest.fixture
def fixture_runs(tmp_path) -> Path:
    """A small run tree with known answers (see test_table.py)."""
    root = tmp_path / "runs"
    # ccfdm cartpole 100k: finals 700, 800, 900 -> mean 800, sample std 100, n=3.
    for seed, final in zip((1, 2, 3), (700.0, 800.0, 900.0)):
        write_run(root, "cartpole_swingup", "ccfdm", seed, 100_000, grid(final, 100_000))
    # ... plus a failed run that must be footnoted, not averaged in.
    write_run(root, "cartpole_swingup", "ccfdm", 4, 100_000, grid(10.0, 100_000), status="failed")
    # ccfdm walker 500k: two seeds; their 100k evals (200, 300) give the 100k row too.
    for seed, final in zip((1, 2), (500.0, 750.0)):
        write_run(root, "walker_walk", "ccfdm", seed, 500_000, grid(final, 500_000))
    # curl cartpole 100k, one seed: std n/a.
    write_run(root, "cartpole_swingup", "curl", 1, 100_000, grid(600.0, 100_000))
    # curl walker, still running at 300k: listed, not averaged in.
    partial = {s: v for s, v in grid(500.0, 500_000).items() if s <= 300_000}
    write_run(root, "walker_walk", "curl", 1, 500_000, partial, status="running")
    return root

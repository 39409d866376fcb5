"""What a finished run's records hold that a broken run's would not: the check the tests that train make beside a
run's status (a run can end "finished" with NaN losses, an evaluation missing or a mean that is not its episodes')."""

import csv
import json
import math
from pathlib import Path

import pytest


def read_rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def assert_finished_run(run_dir, env_steps: int, eval_steps, losses=("critic_loss", "actor_loss")) -> list[dict]:
    """meta.json: finished, its budget `env_steps`, its segments spanning 0..env_steps end to end; eval.csv: one row
    at each of `eval_steps` (the run's eval grid, in order), each mean_return finite and the mean of its
    episode_returns; train.csv: rows, each of `losses` logged and finite. Returns eval.csv's rows."""
    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["env_steps"] == env_steps, (meta["status"], meta["env_steps"])
    spans = [s["env_steps"] for s in meta["segments"]]
    assert spans[0][0] == 0 and spans[-1][1] == env_steps, spans
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:])), f"segments leave a gap: {spans}"
    rows = read_rows(run_dir / "eval.csv")
    assert [int(r["env_step"]) for r in rows] == list(eval_steps)
    for r in rows:
        episodes = [float(x) for x in r["episode_returns"].split(";")]
        mean = float(r["mean_return"])
        assert math.isfinite(mean) and mean == pytest.approx(sum(episodes) / len(episodes), abs=1e-3), r
    train = read_rows(run_dir / "train.csv")
    assert train, "train.csv has no row"
    for name in losses:
        values = [float(r[name]) for r in train if r.get(name)]
        assert values and all(math.isfinite(v) for v in values), f"train.csv {name}: {values}"
    return rows


def copy_for_evaluation(run_dir, dest) -> Path:
    """What the evaluation tools (ccfdm.view, ccfdm.generalize) read of a finished run, copied to `dest`: its config,
    meta.json and last checkpoint, so that they write their files beside a copy, not into a run other tests read."""
    import shutil

    run_dir, dest = Path(run_dir), Path(dest)
    (dest / "checkpoints").mkdir(parents=True)
    for name in ("config.yaml", "meta.json", "checkpoints/latest.pt"):
        shutil.copy(run_dir / name, dest / name)
    return dest

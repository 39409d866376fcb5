"""A finished run's final Rerun recording (`<run_dir>/rerun/final.rrd`, written by `python -m ccfdm.view --final`)
read back: its provenance properties, and the checks `make check-results` applies to each committed one."""

from __future__ import annotations

import json
from pathlib import Path

from ccfdm.harness.run_record import EVAL_NAME, FINAL_RECORDING, FINAL_RECORDING_MAX_BYTES, META_NAME, read_rows

FINAL_PROPERTY = "final"  # the recording property that holds its provenance (ccfdm.view.final_facts)
REPLAYED_EPISODE = "last evaluation, first episode"  # the episode a final recording replays, where it could


def read_properties(path: Path) -> dict[str, dict]:
    """The recording properties of an .rrd (`__properties/<name>` entities), as {name: {field: value}}."""
    from rerun.chunk import RrdReader  # only a reader of recordings needs rerun

    prefix, props = "/__properties/", {}
    for chunk in RrdReader(path).stream():
        entity = str(chunk.entity_path)
        if not entity.startswith(prefix):
            continue
        batch = chunk.to_record_batch()
        fields = props.setdefault(entity[len(prefix):], {})
        for name, column in zip(batch.schema.names, batch.columns):
            if name.startswith("rerun."):  # the row ids
                continue
            cell = column.to_pylist()[-1]  # an AnyValues field is named as sent, an archetype's <archetype>:<field>
            fields[name.rsplit(":", 1)[-1]] = cell[0] if isinstance(cell, list) and len(cell) == 1 else cell
    return props


def final_recording_problems(run_dir: Path) -> list[str]:
    """What is wrong with a run record's final recording, if it has one: over the size bound; not of this run's
    networks (checkpoint env step against meta.json's budget), no commit; an episode it says it replays whose
    return is not the first of eval.csv's last row. [] when it is right or absent."""
    run_dir = Path(run_dir)
    path = run_dir / FINAL_RECORDING
    if not path.exists():
        return []
    name = f"{run_dir}/{FINAL_RECORDING}"
    problems = []
    if path.stat().st_size > FINAL_RECORDING_MAX_BYTES:
        problems.append(f"{name}: {path.stat().st_size} bytes, over {FINAL_RECORDING_MAX_BYTES}")
    facts = read_properties(path).get(FINAL_PROPERTY)
    if not facts:
        return [*problems, f"{name}: no `{FINAL_PROPERTY}` properties (its provenance)"]
    meta = json.loads((run_dir / META_NAME).read_text())
    last = read_rows(run_dir / EVAL_NAME)[-1]
    if not facts.get("recorded_at_commit") or facts["recorded_at_commit"] == "None":
        problems.append(f"{name}: no commit it was recorded at")
    if int(facts.get("checkpoint_env_step", -1)) != int(meta.get("env_steps", -2)):
        problems.append(f"{name}: networks of env step {facts.get('checkpoint_env_step')}, the run's budget is "
                        f"{meta.get('env_steps')}")
    first = float(last["episode_returns"].split(";")[0])
    if facts.get("episode") == REPLAYED_EPISODE and abs(float(facts["episode_return"]) - first) > 5e-4:
        problems.append(f"{name}: replays the last evaluation's first episode, return {facts['episode_return']:.4f}, "
                        f"but eval.csv's is {first:.4f}")
    return problems

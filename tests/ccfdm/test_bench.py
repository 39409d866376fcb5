"""`make bench` over the agent registry: every pixel agent's update is timed and its conv passes counted (the
measurements themselves: tests/ccfdm/harness/test_measure.py)."""

import json

import pytest

from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.hydra_config import compose


@pytest.mark.integration
def test_the_updates_of_every_pixel_agent_of_the_registry_are_timed_with_their_conv_passes(tmp_path, capsys):
    from ccfdm.bench import main

    path = main(["--updates-only", "--batch-sizes", "4", "--repeats", "1", "--out", str(tmp_path), "--device", "cpu"])
    rows = json.loads(path.read_text())["updates"]
    pixel_agents = [a for a in agent_names() if compose([f"agent={a}"]).agent.obs_type == "pixels"]
    assert [r["agent"] for r in rows] == pixel_agents
    for row in rows:
        assert row["batch_size"] == 4 and row["update_s"] > 0, row
        # every update encodes its batch and trains the encoder through the critic at least
        assert row["conv_forwards_per_update"] >= 1 and row["conv_backwards_per_update"] >= 1, row
        assert row["conv_bound_s"] > 0 and row["update_over_bound"] > 0, row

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


@pytest.mark.integration
def test_the_checkpoint_cost_writes_the_whole_replay_first_then_only_the_new_frames(tmp_path):
    from ccfdm.bench import main

    path = main(["--checkpoint-cost", "sac_pixel:cartpole_swingup", "--checkpoint-env-steps", "2000",
                 "--checkpoint-new-env-steps", "1000", "--batch-sizes", "8", "--out", str(tmp_path), "--device", "cpu"])
    assert path.name.startswith("checkpoint-cpu-")
    cost = json.loads(path.read_text())["checkpoint"]
    # action repeat 8: 125 agent steps an episode, each episode's first frame a slot of its own
    assert cost["replay_slots"] == 3 * (125 + 1)
    frame_bytes = 3 * 84 * 84
    assert 125 * frame_bytes < cost["new_chunk_bytes"] < 2 * 126 * frame_bytes, "the last episode's frames alone"
    assert cost["store_bytes"] > cost["latest_pt_bytes"] + 3 * 125 * frame_bytes, "the whole replay, once"
    assert cost["first_checkpoint_s"] > 0 and cost["checkpoint_s"] > 0

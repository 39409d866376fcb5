"""Which preset a run's recorded config is: relabelled where a default moved and an ablation names the
difference, refused otherwise (the committed run of the batch-size ablation trained under `merged`)."""

import copy
import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from ccfdm.harness import method_labels

REPO = Path(__file__).resolve().parents[3]
MERGED_RUN = REPO / "results/runs/cartpole_swingup/ccfdm+batch_size_128+schedule_merged/100k/seed1"


def recorded(run_dir: Path) -> tuple[dict, dict]:
    return (json.loads((run_dir / "meta.json").read_text()),
            OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml")))


def test_a_run_of_a_default_that_has_since_changed_is_relabelled_by_its_config():
    meta, config = recorded(MERGED_RUN)
    assert meta["method"] == "ccfdm+batch_size_128" and config["agent"]["update_schedule"] == "merged"
    assert method_labels.config_label(meta, config) == ("ccfdm+batch_size_128+schedule_merged", None)


def test_a_config_that_matches_its_preset_keeps_its_label():
    meta, config = recorded(MERGED_RUN)
    config = copy.deepcopy(config)
    config["agent"]["update_schedule"] = "aux_first"  # what ccfdm+batch_size_128 composes today
    assert method_labels.config_label(meta, config) == ("ccfdm+batch_size_128", None)


@pytest.mark.parametrize("field, value", [("hidden_dim", 64), ("batch_size", 256)])
def test_a_difference_no_ablation_explains_is_refused_naming_the_field(field, value):
    meta, config = recorded(MERGED_RUN)
    config = copy.deepcopy(config)
    config["agent"][field] = value
    label, reason = method_labels.config_label(meta, config)
    assert label is None and f"agent.{field} ({value}, preset" in reason and "ccfdm+batch_size_128" in reason


def test_fields_added_after_a_run_trained_are_not_held_against_it():
    meta, config = recorded(MERGED_RUN)
    config = copy.deepcopy(config)
    del config["agent"]["fdm_init"]
    assert method_labels.config_label(meta, config)[0] == "ccfdm+batch_size_128+schedule_merged"



def test_the_no_fdm_run_recorded_before_its_dead_settings_were_left_out_keeps_its_label():
    run = REPO / "results/runs/cartpole_swingup/ccfdm_code+no_fdm/100k/seed1"
    meta, config = recorded(run)
    assert config["agent"]["curl_weight"] == 0.2, "the record predates the deletion"
    assert method_labels.config_label(meta, config) == ("ccfdm_code+no_fdm", None)
    config["agent"]["aux_update_every"] = 1  # a setting with an effect still decides
    assert method_labels.config_label(meta, config)[0] != "ccfdm_code+no_fdm"

import pytest

from ccfdm.harness import agent_registry
from ccfdm.harness.hydra_config import compose


def test_the_class_read_from_an_agent_file_is_the_one_hydra_instantiates():
    for name in agent_registry.agent_names():
        assert agent_registry.agent_class(name) == compose([f"agent={name}"]).agent["_target_"], name


def test_the_presets_of_the_method_under_study_are_the_agents_of_its_class():
    assert agent_registry.focus_agents() == ["ccfdm", "ccfdm_code"]


def test_an_agent_file_without_a_class_is_refused_by_path(tmp_path, monkeypatch):
    (tmp_path / "ccfdm.yaml").write_text("defaults:\n  - _sac_core\nname: ccfdm\n  _target_: indented.Not\n")
    monkeypatch.setattr(agent_registry, "AGENT_CONFIG_DIR", tmp_path)
    with pytest.raises(ValueError, match=r"ccfdm\.yaml: names no _target_"):
        agent_registry.focus_agents()

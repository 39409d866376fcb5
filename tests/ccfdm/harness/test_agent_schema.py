"""The typed agent configs: each agent's YAML read into its dataclass, bad fields named, no value changed."""

import dataclasses

import pytest
from omegaconf import OmegaConf

from ccfdm.agent import CCFDMConfig
from ccfdm.harness.agent_registry import agent_names
from ccfdm.harness.agent_schema import AgentConfig, typed_agent_config
from ccfdm.harness.hydra_config import compose


@pytest.mark.parametrize("name", agent_names())
def test_every_agent_reads_into_its_own_dataclass_with_every_value_unchanged(name):
    node = compose([f"agent={name}", "task=cheetah_run"]).agent  # cheetah_run: the per-task lr resolves
    config = typed_agent_config(node)
    assert isinstance(config, AgentConfig)
    assert isinstance(config, CCFDMConfig) == name.startswith("ccfdm")
    # the run's config.yaml (and its fingerprint) is the composed node: typing must not move a value
    composed = OmegaConf.to_container(node, resolve=True)
    typed = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(config).items()}
    assert typed == composed


@pytest.mark.parametrize("override, message", [
    ("agent.batch_size=abc", r"agent\.batch_size: Value 'abc' of type 'str' could not be converted to Integer"),
    ("agent.batch_size=true", r"agent\.batch_size: .*bool"),
    ("agent.encoder_tanh=maybe", r"agent\.encoder_tanh: .*not a valid bool"),
    ("+agent.hiden_dim=64", r"agent\.hiden_dim: not a setting of ccfdm\.agent\.CCFDMConfig"),
    ("agent.curl_weight=1.5", r"agent\.curl_weight: must be in \[0, 1\], got 1\.5"),
    ("agent.similarity=cosine", r"agent\.similarity: 'cosine' is not one of bilinear, dot"),
    ("agent.alpha_betas=[0.5]", r"agent\.alpha_betas: must be two numbers in \[0, 1\)"),
    ("agent.actor_log_std_min=3", r"agent\.actor_log_std_min: 3\.0 must be below agent\.actor_log_std_max"),
    ("agent.aux_lr=0", r"agent\.aux_lr: must be > 0, got 0\.0"),
    ("agent.intrinsic_decay=nan", r"agent\.intrinsic_decay: must be >= 0, got nan"),
])
def test_a_bad_field_is_refused_in_one_line_naming_it(override, message):
    with pytest.raises(ValueError, match=message) as caught:
        typed_agent_config(compose(["agent=ccfdm", override]).agent)
    assert "\n" not in str(caught.value)


def test_a_baseline_pins_what_its_paper_fixes():
    with pytest.raises(ValueError, match=r"agent\.augmentation: rad is the random-crop agent, got 'shift'"):
        typed_agent_config(compose(["agent=rad", "agent.augmentation=shift", "agent.crop_size=100"]).agent)
    with pytest.raises(ValueError, match=r"agent\.obs_type: sac_state needs state observations"):
        typed_agent_config(compose(["agent=sac_state", "agent.obs_type=pixels", "agent.crop_size=100"]).agent)


# Settings the suite reads from the run's config for every agent, rather than the agent from its typed config:
# the class and name (instantiation, records), the observations and their frame size (the environment), the crop
# and the augmentation (the viewer's run facts, profile=tiny's frame size), the batch size (the conv compute's
# measurement), an own protocol's action repeat and seed steps (the loop).
READ_BY_THE_HARNESS = {"_target_", "name", "obs_type", "render_size", "crop_size", "augmentation", "batch_size",
                       "action_repeat", "num_expl_steps"}


def settings_read_building(name: str) -> tuple[set[str], set[str]]:
    """(the fields of the agent's typed config, those its constructor reads), on cartpole_swingup's shapes."""
    import hydra

    config = typed_agent_config(compose([f"agent={name}", "profile=tiny"]).agent)  # checked first: check() reads all
    names = {f.name for f in dataclasses.fields(config)}
    read: set[str] = set()

    class Reading(type(config)):
        def __getattribute__(self, attribute):
            if attribute in names:
                read.add(attribute)
            return object.__getattribute__(self, attribute)

    config.__class__ = Reading
    obs_shape = (9, config.render_size, config.render_size) if config.obs_type == "pixels" else (5,)
    read.clear()  # the shapes above are the harness's reads
    hydra.utils.get_class(config._target_)(obs_shape, (1,), "cpu", config)
    return names, read


@pytest.mark.parametrize("name", agent_names())
def test_no_agent_carries_a_setting_it_does_not_read(name):
    """Every field of an agent's typed config is read, by its constructor (a setting of another method's, such as
    a representation loss's schedule on plain SAC, would not be) or by the harness for every agent."""
    names, read = settings_read_building(name)
    assert names - read - READ_BY_THE_HARNESS == set(), "settings the agent carries and nothing reads"

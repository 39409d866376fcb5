"""What docs/presets.md ("The ablations, and what each removes") and docs/protocol.md (crop offsets) say about the
configs stays true: `ccfdm_code+no_fdm` is CURL at half the contrastive frequency, `+no_curiosity` and `+no_fdm`
differ in the forward model alone, an ablation label alone does not change a config, and the crop agents' offsets
are 0..15 (CURL's code) or 0..16 (RAD's)."""

import pytest
import torch

from ccfdm.agent import FDM_SETTINGS
from ccfdm.harness.ablations import ablation_overrides
from ccfdm.harness.augment import CROP_OFFSETS, random_crop
from ccfdm.harness.hydra_config import compose
from ccfdm.harness.method_labels import preset_agent
from ccfdm.harness.replay import FixedBatchReplay
from ccfdm.harness.validation import instantiate_agent, validate

# What CCFDM's no-FDM config holds that CURL's lacks: the two switches and the similarity of the contrast (W or
# a dot product), each with an effect; the settings only the FDM reads are left out (FDM_SETTINGS).
SWITCHES = {"fdm", "curiosity", "similarity"}


@pytest.mark.parametrize("task, differs", [
    ("cartpole_swingup", {"aux_update_every"}),
    ("cheetah_run", {"aux_update_every", "actor_lr", "critic_lr"}),  # CURL's 2e-4 on cheetah_run
])
def test_ccfdm_code_no_fdm_is_curl_but_for_the_contrastive_frequency(task, differs):
    ablated, curl = preset_agent("ccfdm_code", "no_fdm", task), preset_agent("curl", None, task)
    assert set(ablated) - set(curl) == SWITCHES
    assert (ablated["fdm"], ablated["curiosity"], ablated["similarity"]) == (False, False, "bilinear")
    assert not set(FDM_SETTINGS) & set(ablated), "no setting without an effect is recorded"
    shared = {k for k in curl if k not in ("_target_", "name") and ablated[k] != curl[k]}
    assert shared == differs
    assert (ablated["aux_update_every"], curl["aux_update_every"]) == (2, 1)


@pytest.mark.parametrize("preset", ["ccfdm", "ccfdm_code"])
@pytest.mark.parametrize("task", ["cartpole_swingup", "cheetah_run"])
def test_no_curiosity_and_no_fdm_differ_in_the_forward_model_alone(preset, task):
    # the ledger's FDM row: both without curiosity, the same schedule, crops, encoder and contrastive optimizer;
    # the one switch, and the settings only the FDM reads (present with it, left out without it)
    with_fdm, without = preset_agent(preset, "no_curiosity", task), preset_agent(preset, "no_fdm", task)
    assert with_fdm["curiosity"] is False and without["curiosity"] is False
    assert set(with_fdm) - set(without) == set(FDM_SETTINGS) and not set(without) - set(with_fdm)
    assert {k for k in without if without[k] != with_fdm[k]} == {"fdm"}


def test_an_ablation_label_alone_changes_no_setting():
    labelled = compose(["agent=ccfdm_code", "ablation=no_fdm", "run_dir=_"])
    assert labelled.agent.fdm and labelled.agent.curiosity  # the sweeps add the table's overrides
    assert ablation_overrides("no_fdm")[:2] == ["agent.fdm=false", "agent.curiosity=false"]


def test_ccfdm_code_no_fdm_updates_as_curl_with_a_contrastive_step_every_second_update(random_batch):
    def build(overrides):
        cfg = compose(["profile=tiny", "task=cartpole_swingup", "run_dir=_", *overrides])
        torch.manual_seed(0)
        return instantiate_agent(cfg, (9, 64, 64), (1,), "cpu")

    g = torch.Generator().manual_seed(1)
    batches = [random_batch(8, (9, 64, 64), generator=g) for _ in range(4)]  # four batches from one stream

    def params_after_updates(agent):
        torch.manual_seed(5)
        for i, batch in enumerate(batches):
            agent.update(FixedBatchReplay(batch), 1000 + 8 * i)
        nets = {f"{m}.{k}": v for m, mod in agent.modules().items() for k, v in mod.state_dict().items()}
        return nets | {"W": agent.W.detach()}

    ablated = build(["agent=ccfdm_code", *ablation_overrides("no_fdm")])
    assert ablated.dynamics is None and len(ablated.aux_opts) == 2  # no h, g; W + encoder, and the encoder again
    w_init = ablated.W.detach().clone()
    a = params_after_updates(ablated)
    b = params_after_updates(build(["agent=curl", "agent.aux_update_every=2"]))
    assert not torch.equal(a["W"], w_init)  # the contrastive steps ran (only they move W)
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("agent, offsets, last", [("ccfdm", "curl_code", 15), ("ccfdm_code", "curl_code", 15),
                                                  ("curl", "curl_code", 15), ("rad", "all", 16)])
def test_the_crop_offsets_docs_protocol_states(agent, offsets, last):
    cfg = compose([f"agent={agent}", "run_dir=_"])
    assert (cfg.agent.render_size, cfg.agent.crop_size, cfg.agent.crop_offsets) == (100, 84, offsets)
    assert 100 - 84 + CROP_OFFSETS[offsets] - 1 == last  # torch.randint's high is exclusive
    torch.manual_seed(0)
    x = torch.arange(100, dtype=torch.float32).view(1, 1, 1, 100).expand(2000, 1, 100, 100)
    left = random_crop(x, 84, offsets)[:, 0, 0, 0]
    assert (left.min().item(), left.max().item()) == (0, last)


def test_ablation_labels_compose_and_unknown_parts_are_named():
    assert ablation_overrides("batch_size_128+schedule_merged") == [
        "agent.batch_size=128", "agent.update_schedule=merged"]
    with pytest.raises(ValueError, match="unknown ablation 'nothing'"):
        ablation_overrides("batch_size_128+nothing")


@pytest.mark.parametrize("field", FDM_SETTINGS)
def test_a_setting_the_fdm_alone_reads_is_refused_without_the_fdm_and_needed_with_it(field):
    base = ["agent=ccfdm_code", "task=cartpole_swingup", "run_dir=_"]
    without_fdm = compose([*base, "agent.fdm=false", "agent.curiosity=false",
                           *(f"~agent.{f}" for f in FDM_SETTINGS if f != field)])
    with pytest.raises(ValueError, match=rf"^agent\.{field}: has no effect without the FDM"):
        validate(without_fdm)
    with pytest.raises(ValueError, match=rf"^agent\.{field}: needed with agent\.fdm=true"):
        validate(compose([*base, f"~agent.{field}"]))

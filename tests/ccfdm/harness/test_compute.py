"""The conv trunk's compute choice: measured once per device and shape, cached, kept across a resume."""

import fcntl
import json
import threading

import pytest
import torch
from omegaconf import OmegaConf

from ccfdm.harness import compute
from ccfdm.harness.nets import ConvCompute, ConvTrunk


def setting(**kw):
    base = {"conv_chunk": "auto", "channels_last": "auto", "precision": "fp32"}
    base.update(kw)
    return OmegaConf.create(base)


def test_auto_measures_once_then_reads_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CCFDM_CACHE", str(tmp_path))
    trunk = ConvTrunk((9, 32, 32))
    calls = []
    real = compute.time_trunk
    monkeypatch.setattr(compute, "time_trunk", lambda *a, **k: calls.append(a[1]) or real(*a, **k))
    chosen, how = compute.resolve(setting(), trunk, 96, torch.device("cpu"))
    assert {c.chunk for c in calls} == {0, 64} and {c.channels_last for c in calls} == {False, True}
    assert chosen in calls and how["source"].startswith("measured")
    cached = json.loads((tmp_path / "conv_compute.json").read_text())
    assert len(cached) == 1 and "batch 96" in next(iter(cached))
    calls.clear()
    again, _ = compute.resolve(setting(), trunk, 96, torch.device("cpu"))
    assert again == chosen and calls == [], "the cache answers"


def test_runs_starting_together_wait_for_one_measurement(tmp_path, monkeypatch):
    # While one run measures (it holds the cache's lock), another waits, then reads that run's choice.
    monkeypatch.setenv("CCFDM_CACHE", str(tmp_path))
    monkeypatch.setattr(compute, "time_trunk", lambda *a, **k: pytest.fail("must not measure again"))
    trunk, device = ConvTrunk((9, 32, 32)), torch.device("cpu")
    result = {}
    with open(tmp_path / "conv_compute.json.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # the first run, measuring
        waiting = threading.Thread(target=lambda: result.update(
            chosen=compute.resolve(setting(), trunk, 96, device)[0]))
        waiting.start()
        waiting.join(timeout=1.0)
        assert waiting.is_alive() and not result, "the second run waits for the lock"
        entry = {"chunk": 64, "channels_last": True, "seconds": {}}
        (tmp_path / "conv_compute.json").write_text(json.dumps({compute.cache_key(trunk, 96, device): entry}))
    waiting.join(timeout=30)
    assert result["chosen"] == ConvCompute(64, True)


def test_recorded_choice_and_explicit_config_win_over_measurement(tmp_path, monkeypatch):
    monkeypatch.setenv("CCFDM_CACHE", str(tmp_path))
    monkeypatch.setattr(compute, "time_trunk", lambda *a, **k: pytest.fail("must not measure"))
    trunk = ConvTrunk((9, 32, 32))
    recorded = {"chunk": 64, "channels_last": True, "autocast": None}
    assert compute.resolve(setting(), trunk, 128, torch.device("cpu"), recorded)[0] == ConvCompute(64, True)
    assert compute.resolve(setting(conv_chunk=32, channels_last=False), trunk, 128, torch.device("cpu"))[0] == \
        ConvCompute(32, False)
    assert compute.resolve(setting(precision="bf16", conv_chunk=0, channels_last=False), trunk, 128,
                           torch.device("cpu"))[0].autocast == "bf16"


@pytest.mark.parametrize("field, value", [("conv_chunk", -1), ("conv_chunk", "big"), ("channels_last", "yes"),
                                          ("precision", "fp16")])
def test_bad_compute_settings_name_their_field(field, value):
    with pytest.raises(ValueError, match=f"compute.{field}"):
        compute.validate(setting(**{field: value}))


def test_bf16_runs_carry_their_precision_in_the_method_label():
    from ccfdm.harness.hydra_config import compose, method_label

    assert method_label("ccfdm", None, "bf16") == "ccfdm+bf16"
    assert method_label("ccfdm", "no_fdm", "fp32") == "ccfdm+no_fdm"
    assert "/ccfdm+bf16/" in compose(["agent=ccfdm", "compute.precision=bf16"]).run_dir


def test_the_plain_pass_is_kept_unless_another_is_clearly_faster():
    plain, nhwc, chunked = ConvCompute(), ConvCompute(channels_last=True), ConvCompute(chunk=64)
    assert compute.choose({plain: 1.0, nhwc: 0.95, chunked: 0.92}) == plain, "within the noise band"
    assert compute.choose({plain: 1.0, nhwc: 0.95, chunked: 0.8}) == chunked
    assert compute.choose({plain: 0.9, nhwc: 1.0, chunked: 1.2}) == plain


def test_a_run_keeps_its_thread_count_on_resume_and_an_explicit_other_count_is_refused():
    from ccfdm.harness.provenance import run_threads

    auto, one, two = (OmegaConf.create({"threads": t}) for t in ("auto", 1, 2))
    assert compute.resolve_threads(one, None) == 1
    assert compute.resolve_threads(auto, None) == torch.get_num_threads()
    assert compute.resolve_threads(auto, 2) == 2, "a resumed run keeps the count it started with"
    assert compute.resolve_threads(two, 2) == 2
    with pytest.raises(ValueError, match=r"^compute\.threads: 1 asked for, but the run in run_dir trained at 2"):
        compute.resolve_threads(one, 2)
    with pytest.raises(ValueError, match=r"^compute\.threads"):
        compute.validate(OmegaConf.create({"conv_chunk": "auto", "channels_last": "auto", "precision": "fp32",
                                           "threads": 0}))
    # runs recorded before the field: the count their device string names
    assert run_threads({"device": "cpu (x86_64, 2 cores, 2 threads)"}) == 2
    assert run_threads({"threads": 1, "device": "cpu (x86_64, 2 cores, 2 threads)"}) == 1
    assert run_threads({"device": "NVIDIA H100"}) is None

"""make soak: a short soak of real tiny runs passes every scenario and writes its report; bad counts are refused."""

import json

import pytest

from sweeps.operations import soak


@pytest.mark.parametrize("flag", ["--kills", "--signals"])
def test_a_count_below_one_is_refused_before_anything_runs(tmp_path, flag, capsys):
    assert soak.main([flag, "0", "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip() == f"error: {flag}: must be >= 1, got 0"
    assert not (tmp_path / "out").exists()


@pytest.mark.system
def test_a_short_soak_survives_every_fault_it_injects(tmp_path):
    assert soak.main(["--kills", "4", "--signals", "2", "--seed", "1", "--out", str(tmp_path)]) == 0
    (path,) = tmp_path.glob("soak-*.json")
    report = json.loads(path.read_text())
    assert report["passed"]
    ran = {s["scenario"]: s for s in report["scenarios"]}
    assert {"kill9", "signals", "disk_full", "damaged", "nonfinite", "study_journal", "campaign",
            "campaign_disk_full"} <= set(ran)
    for s in ran.values():
        assert s["failures"] == [] and (s.get("skipped") or s["passes"] == s["injections"] > 0), s
    assert ran["kill9"]["injections"] == 4 and max(ran["kill9"]["env_steps_lost"]) <= 1000 + 8 * 20

"""The one writer of run records into results/runs: portable paths, new / same run / another run."""

import json

import pytest

from sweeps.operations import landing


def a_run(path, start="2026-12-18T07:00:00+00:00", fingerprint="abc", extra=""):
    path.mkdir(parents=True)
    (path / "meta.json").write_text(json.dumps({"config_fingerprint": fingerprint, "start_time": start,
                                                "run_dir": str(path), "argv": [str(landing.PROJECT_ROOT / "x")]}))
    (path / "eval.csv").write_text("env_step\n0\n" + extra)
    return path


def test_records_are_portable_and_land_once_never_over_another_run(tmp_path):
    run = a_run(tmp_path / "store" / "runs" / "t" / "m" / "100k" / "seed1")
    files = landing.portable_records(run, "results/runs/t/m/100k/seed1")
    meta = json.loads(files["meta.json"])
    assert meta["run_dir"] == "results/runs/t/m/100k/seed1" and meta["argv"] == ["x"], "no path of this machine"
    assert set(files) == {"meta.json", "eval.csv"}, "only the small records it has"
    target = tmp_path / "results" / "runs" / "t" / "m" / "100k" / "seed1"
    assert landing.land(target, files) == "new"
    assert landing.land(target, files) == "unchanged"
    (run / "generalization.csv").write_text("setting\nclean\n")  # evaluated after it finished
    assert landing.land(target, landing.portable_records(run, "results/runs/t/m/100k/seed1")) == "updated"
    assert (target / "generalization.csv").exists()
    other = a_run(tmp_path / "other", start="2026-12-19T00:00:00+00:00", extra="10\n")
    before = {p.name: p.read_bytes() for p in target.iterdir()}
    assert landing.land(target, landing.portable_records(other, "results/runs/t/m/100k/seed1")) == "other run"
    assert {p.name: p.read_bytes() for p in target.iterdir()} == before, "another run is never written over it"


def test_the_suites_cache_is_named_not_recorded_and_a_store_under_it_still_lands_relative(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("CCFDM_CACHE", str(cache))
    run = a_run(cache / "campaign" / "runs" / "t" / "m" / "100k" / "seed1")
    meta = json.loads((run / "meta.json").read_text())
    meta["conv_compute_source"] = {"source": f"measured ({cache}/conv_compute.json)"}  # as the trunk records it
    (run / "meta.json").write_text(json.dumps(meta))
    landed = json.loads(landing.portable_records(run, "results/runs/t/m/100k/seed1")["meta.json"])
    assert landed["run_dir"] == "results/runs/t/m/100k/seed1", "the run's own directory first"
    assert landed["conv_compute_source"]["source"] == "measured (<cache dir>/conv_compute.json)"
    assert str(tmp_path) not in json.dumps(landed), "no path of this machine"
    scratch = cache / "window"  # a scratch folder under the cache is still named as the scratch
    windowed = a_run(scratch / "runs" / "seed1")
    (windowed / "config.yaml").write_text(f"work: {scratch}/ckpt\n")
    assert landing.portable_records(windowed, "results/runs/seed1", scratch=scratch)["config.yaml"] == \
        b"work: <window scratch>/ckpt\n"


def test_a_scratch_folder_is_named_not_recorded(tmp_path):
    scratch = tmp_path / "scratch"
    run = a_run(scratch / "runs" / "seed1")
    (run / "config.yaml").write_text(f"cache: {scratch}/cache\n")
    files = landing.portable_records(run, "results/runs/seed1", scratch=scratch)
    assert files["config.yaml"].decode() == f"cache: {landing.SCRATCH_PLACEHOLDER}/cache\n"


def test_a_finished_run_whose_records_differ_from_its_digests_is_not_landed(tmp_path):
    from ccfdm.harness.run_record import record_digests

    run = a_run(tmp_path / "run")
    (run / "config.yaml").write_text(f"run_dir: {run}\n")
    meta = json.loads((run / "meta.json").read_text())
    meta.update(status="finished", records=record_digests(run))  # as the trainer writes it when the run ends
    (run / "meta.json").write_text(json.dumps(meta))
    assert "eval.csv" in landing.portable_records(run, "results/runs/t/m/100k/seed1")
    (run / "eval.csv").write_text("env_step\n0\n1000\n")
    with pytest.raises(ValueError, match=r"^eval\.csv: .* differ from what meta\.json recorded as the run finished"):
        landing.portable_records(run, "results/runs/t/m/100k/seed1")


def test_a_sealed_meta_json_is_sealed_again_once_its_paths_are_portable(tmp_path):
    from ccfdm.harness.run_record import RunRecord, read_meta

    run = tmp_path / "store" / "runs" / "t" / "m" / "100k" / "seed1"
    RunRecord(run).write_meta(run_dir=str(run), status="running")
    files = landing.portable_records(run, "results/runs/t/m/100k/seed1")
    (tmp_path / "landed.json").write_bytes(files["meta.json"])
    assert read_meta(tmp_path / "landed.json")["run_dir"] == "results/runs/t/m/100k/seed1"


def test_the_trainers_csv_records_land_byte_for_byte_so_their_digests_still_hold(tmp_path):
    from ccfdm.harness.run_record import CSVLog, check_finished_digests, record_digests

    run = a_run(tmp_path / "store" / "seed1")
    (run / "eval.csv").unlink()
    for name in ("eval.csv", "train.csv"):  # as the trainer writes them: the csv module ends rows with CRLF
        log = CSVLog(run / name)
        for step in (0, 1000):
            log.write({"env_step": step, "mean_return": 1.5})
    assert b"\r\n" in (run / "eval.csv").read_bytes()
    meta = json.loads((run / "meta.json").read_text())
    meta.update(status="finished", records=record_digests(run))
    (run / "meta.json").write_text(json.dumps(meta))
    target = tmp_path / "results" / "runs" / "seed1"
    assert landing.land(target, landing.portable_records(run, "results/runs/seed1")) == "new"
    for name in ("eval.csv", "train.csv"):
        assert (target / name).read_bytes() == (run / name).read_bytes()
    check_finished_digests(target, json.loads((target / "meta.json").read_text()))  # the table's check passes

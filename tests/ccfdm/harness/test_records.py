"""A run directory's files as the trainer writes them (RunRecord), and the layout every run shares."""

import pytest

from ccfdm.harness.run_record import layout
from ccfdm.harness.run_record.record import META_SEAL, RunRecord, read_meta


def test_a_run_record_writes_its_meta_sealed_and_refuses_a_damaged_one_naming_the_file(tmp_path):
    record = RunRecord(tmp_path / "run")
    assert not record.exists() and record.stop_path == tmp_path / "run" / layout.STOP_NAME
    record.write_meta(status="running", seed=1)
    record.write_meta(status="finished")
    assert read_meta(record.meta_path) == {"status": "finished", "seed": 1,
                                                    META_SEAL: read_meta(record.meta_path)[
                                                        META_SEAL]}
    assert RunRecord(tmp_path / "run").meta["status"] == "finished", "a second record reads it back"
    record.meta_path.write_text(record.meta_path.read_text().replace('"finished"', '"finishes"'))
    with pytest.raises(ValueError, match=r"meta\.json: damaged: .*nothing was changed: repair or remove the run dir"):
        RunRecord(tmp_path / "run")


def test_one_layout_of_run_directories_and_runs_found_outside_checkpoint_folders(tmp_path):
    path = layout.run_dir_for(tmp_path, "cartpole_swingup", "ccfdm_code+no_fdm", 100_000, 3)
    assert path == str(tmp_path / "cartpole_swingup" / "ccfdm_code+no_fdm" / "100k" / "seed3")
    for run in ("a/seed1", "b/seed2", f"b/seed2/{layout.CHECKPOINT_DIR}/old"):
        (tmp_path / run).mkdir(parents=True)
        (tmp_path / run / layout.META_NAME).write_text("{}")
    assert layout.find_runs(tmp_path) == [tmp_path / "a/seed1", tmp_path / "b/seed2"]
    assert layout.find_runs(tmp_path / "missing") == []


@pytest.mark.parametrize("status, after", [("interrupted", "pruned"), ("failed", "pruned"), ("finished", "finished")])
def test_a_study_prunes_an_unfinished_run_from_its_written_evaluations_but_never_a_finished_one(tmp_path, status,
                                                                                               after):
    RunRecord(tmp_path / "run").write_meta(status=status)
    RunRecord(tmp_path / "run").prune_unfinished()
    assert RunRecord(tmp_path / "run").meta["status"] == after
    RunRecord(tmp_path / "none").prune_unfinished()
    assert not RunRecord(tmp_path / "none").exists(), "no record is made for a run that never started"

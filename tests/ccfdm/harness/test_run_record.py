"""A run's record (ccfdm.harness.run_record): the one atomic write, the CSV logs, the run directory's files as
the trainer writes them and the layout every run shares, the digests that name a damaged record, and checkpoint
files refused by name before torch reads them as other weights."""

import errno
import hashlib

import pytest
import torch

from ccfdm.harness import run_record
from ccfdm.harness.run_record import (
    META_SEAL,
    CSVLog,
    RunRecord,
    check_record_digests,
    read_meta,
    read_rows,
    read_torch_file,
    record_digests,
)

# ---- The one atomic write: a write that runs out of space leaves the old file and no part


def test_a_failed_atomic_write_leaves_the_old_file_and_no_part(tmp_path):
    path = tmp_path / "meta.json"
    path.write_text("old")

    def full(f):
        f.write(b"new, half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(run_record.DiskFull) as caught:
        run_record.atomic_write(path, full)
    assert caught.value.filename == str(path) and caught.value.errno == errno.ENOSPC
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["meta.json"]


# ---- The CSV logs: a row that does not fit leaves no part behind


def test_a_csv_row_that_does_not_fit_leaves_no_part_behind(tmp_path, monkeypatch):
    log = CSVLog(tmp_path / "eval.csv", ["env_step", "mean_return"])
    log.write({"env_step": 0, "mean_return": 1.0})
    before = (tmp_path / "eval.csv").read_bytes()
    real_open = open

    class FullFile:
        def __init__(self, *a, **k):
            self.f = real_open(*a, **k)

        def write(self, text):
            self.f.write(text[:3])
            self.f.flush()
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    monkeypatch.setattr("builtins.open", FullFile)
    with pytest.raises(run_record.DiskFull):
        log.write({"env_step": 1000, "mean_return": 2.0})
    monkeypatch.undo()
    assert (tmp_path / "eval.csv").read_bytes() == before


# ---- A run directory's files as the trainer writes them (RunRecord), and the layout every run shares


def test_a_run_record_writes_its_meta_sealed_and_refuses_a_damaged_one_naming_the_file(tmp_path):
    record = RunRecord(tmp_path / "run")
    assert not record.exists() and record.stop_path == tmp_path / "run" / run_record.STOP_NAME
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
    path = run_record.run_dir_for(tmp_path, "cartpole_swingup", "ccfdm_code+no_fdm", 100_000, 3)
    assert path == str(tmp_path / "cartpole_swingup" / "ccfdm_code+no_fdm" / "100k" / "seed3")
    for run in ("a/seed1", "b/seed2", f"b/seed2/{run_record.CHECKPOINT_DIR}/old"):
        (tmp_path / run).mkdir(parents=True)
        (tmp_path / run / run_record.META_NAME).write_text("{}")
    assert run_record.find_runs(tmp_path) == [tmp_path / "a/seed1", tmp_path / "b/seed2"]
    assert run_record.find_runs(tmp_path / "missing") == []


@pytest.mark.parametrize("status, after", [("interrupted", "pruned"), ("failed", "pruned"), ("finished", "finished")])
def test_a_study_prunes_an_unfinished_run_from_its_written_evaluations_but_never_a_finished_one(tmp_path, status,
                                                                                               after):
    RunRecord(tmp_path / "run").write_meta(status=status)
    RunRecord(tmp_path / "run").prune_unfinished()
    assert RunRecord(tmp_path / "run").meta["status"] == after
    RunRecord(tmp_path / "none").prune_unfinished()
    assert not RunRecord(tmp_path / "none").exists(), "no record is made for a run that never started"


# ---- The digests a checkpoint keeps name a damaged record; meta.json carries its own digest


def test_record_digests_name_a_damaged_record_and_truncate_to_drops_later_rows(tmp_path):
    (tmp_path / "config.yaml").write_text("seed: 1\n")
    log = CSVLog(tmp_path / "train.csv")
    log.write({"env_step": 1000, "critic_loss": 0.5})
    digests = record_digests(tmp_path)  # as a checkpoint at env step 1000 keeps them
    assert digests["eval.csv"] == {"bytes": 0, "sha256": hashlib.sha256(b"").hexdigest()}
    log.write({"env_step": 1000, "critic_loss": 0.4})  # logged by the update after the checkpoint
    check_record_digests(tmp_path, digests, 1000)  # rows after the checkpoint are no damage
    log.truncate_to(digests["train.csv"]["bytes"])
    assert [r["critic_loss"] for r in read_rows(tmp_path / "train.csv")] == ["0.5"]
    (tmp_path / "config.yaml").write_text("seed: 2\n")
    with pytest.raises(ValueError, match=r"config\.yaml: .* differs from what the checkpoint at env step 1000"):
        check_record_digests(tmp_path, digests, 1000)
    (tmp_path / "config.yaml").write_text("seed: 1\n")
    (tmp_path / "train.csv").write_bytes((tmp_path / "train.csv").read_bytes()[:10])
    with pytest.raises(ValueError, match=r"train\.csv: .* holds 10 bytes, the checkpoint at env step 1000 recorded"):
        check_record_digests(tmp_path, digests, 1000)


def test_meta_json_carries_its_own_digest_and_a_bit_flip_that_keeps_it_json_is_named(tmp_path):
    record = RunRecord(tmp_path)
    record.write_meta(status="running", task="cartpole_swingup")
    assert read_meta(record.meta_path)["status"] == "running"
    text = record.meta_path.read_text()
    record.meta_path.write_text(text.replace('"running"', '"runnimg"'))  # still JSON
    with pytest.raises(ValueError, match=r"meta\.json is damaged: its fields do not match its own digest"):
        read_meta(record.meta_path)
    record.meta_path.write_text('{"status": "finished"}')  # written before the digest existed: read as it is
    assert read_meta(record.meta_path) == {"status": "finished"}


# ---- Checkpoint files: a flipped bit or a cut file is refused by name before torch reads it as other weights


def saved(tmp_path):
    path = tmp_path / "latest.pt"
    torch.save({"w": torch.arange(4096, dtype=torch.float32)}, path)
    return path


def test_a_whole_checkpoint_loads(tmp_path):
    assert torch.equal(read_torch_file(saved(tmp_path))["w"], torch.arange(4096, dtype=torch.float32))


def test_a_flipped_bit_in_the_weights_is_caught_by_the_crc(tmp_path):
    path = saved(tmp_path)
    data = bytearray(path.read_bytes())
    data[data.find(bytes(torch.tensor([2000.0]).numpy().tobytes()))] ^= 0x10  # inside the tensor's bytes
    path.write_bytes(bytes(data))
    assert torch.load(path, weights_only=False)["w"][2000] != 2000.0, "torch.load alone reads other weights"
    with pytest.raises(ValueError, match=r"latest\.pt is damaged: .* does not match its CRC-32"):
        read_torch_file(path)


def test_a_truncated_checkpoint_is_named(tmp_path):
    path = saved(tmp_path)
    path.write_bytes(path.read_bytes()[:5000])
    with pytest.raises(ValueError, match=r"latest\.pt is not a whole checkpoint"):
        read_torch_file(path)


def test_the_record_owns_the_checkpoint_it_vouches_for_and_refuses_another_config_or_a_damaged_log(tmp_path):
    record = RunRecord(tmp_path / "run")
    record.start("seed: 1\n", {"config_fingerprint": "abc"})
    record.begin_segment(0, False, {"commit": "c0", "dirty": False, "host": "h", "cpu_platform": "p"}, {"threads": 1})
    record.log_eval({"env_step": 0, "agent_step": 0, "mean_return": "1.0", "std_return": "0.0",
                     "episode_returns": "1.0", "wall_time_s": "0.1"})
    record.save_checkpoint({"counters": {"env_step": 1000}, "metric_window": {}, "fingerprint": "abc",
                            "w": torch.arange(3)})
    assert RunRecord(record.dir).meta["segments"][-1]["env_steps"] == [0, 1000], "the segment reaches the checkpoint"
    state = record.load_checkpoint("abc")
    assert torch.equal(state["w"], torch.arange(3)) and state["records"] == record.digests()
    with pytest.raises(ValueError, match="belongs to another config"):
        record.load_checkpoint("other")
    with pytest.raises(ValueError, match=r"run_dir: .* holds a run with a different config"):
        RunRecord(record.dir).check_config("other")
    with open(record.eval.path, "r+b") as f:  # a bit of the vouched-for eval.csv flipped
        f.seek(3)
        byte = f.read(1)
        f.seek(3)
        f.write(bytes([byte[0] ^ 1]))
    with pytest.raises(ValueError, match=r"eval\.csv: .* differs from what the checkpoint at env step 1000"):
        record.load_checkpoint("abc")

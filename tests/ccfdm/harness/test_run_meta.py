"""The digests a checkpoint keeps name a damaged record; meta.json carries its own digest."""

import hashlib

import pytest

from ccfdm.harness.run_record.logs import read_rows
from ccfdm.harness.run_record.record import CSVLog, RunRecord, check_record_digests, read_meta, record_digests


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

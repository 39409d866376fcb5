"""Provenance: a run's `dirty` flag says whether the code differs from the commit, not the records beside it, and
the commits and CPU platforms a run trained under are read from its segments; writes that run out of space leave
no part; the digests a checkpoint keeps name a damaged record."""

import errno
import subprocess

import pytest

from ccfdm.harness import records


def test_records_pages_and_docs_leave_a_checkout_clean_and_code_does_not(tmp_path, monkeypatch):
    def git(*args):
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    for path, text in (("ccfdm/loop.py", "x = 1\n"), ("results/campaign.md", "a\n"), ("docs/page.md", "a\n"),
                       ("README.md", "a\n")):
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / path).write_text(text)
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "c")
    monkeypatch.setattr(records, "PROJECT_ROOT", tmp_path)
    assert records.git_state()["dirty"] is False
    for path in ("results/campaign.md", "docs/page.md", "README.md"):  # what a harvest or a docs edit changes
        (tmp_path / path).write_text("b\n")
    assert records.git_state()["dirty"] is False
    (tmp_path / "ccfdm/loop.py").write_text("x = 2\n")
    assert records.git_state()["dirty"] is True


def test_training_commits_and_platforms_come_from_the_segments_in_order_with_dirty_commits_marked():
    segments = [{"commit": "a" * 40, "dirty": False, "cpu_platform": "AuthenticAMD AVX2 torch 2.13.0+cpu"},
                {"commit": "b" * 40, "dirty": True, "cpu_platform": "GenuineIntel AVX512 torch 2.13.0+cpu"},
                {"commit": "b" * 40, "dirty": False, "cpu_platform": "GenuineIntel AVX512 torch 2.13.0+cpu"}]
    meta = {"commit": "b" * 40, "dirty": False, "cpu_platform": "GenuineIntel AVX512 torch 2.13.0+cpu",
            "segments": segments}
    assert records.training_commits(meta) == "aaaaaaaaaa;bbbbbbbbbb (dirty)"
    assert records.training_platforms(meta) == ("AuthenticAMD AVX2 torch 2.13.0+cpu;"
                                                "GenuineIntel AVX512 torch 2.13.0+cpu")
    # A run recorded before segments and platforms: its one commit, no platform.
    assert records.training_commits({"commit": "c" * 40, "dirty": True}) == "cccccccccc (dirty)"
    assert records.training_platforms({"commit": "c" * 40, "segments": [{"commit": "c" * 40}]}) == ""


def test_a_failed_atomic_write_leaves_the_old_file_and_no_part(tmp_path):
    path = tmp_path / "meta.json"
    path.write_text("old")

    def full(f):
        f.write(b"new, half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(records.DiskFull) as caught:
        records.atomic_write(path, full)
    assert caught.value.filename == str(path) and caught.value.errno == errno.ENOSPC
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["meta.json"]


def test_a_csv_row_that_does_not_fit_leaves_no_part_behind(tmp_path, monkeypatch):
    log = records.CSVLog(tmp_path / "eval.csv", ["env_step", "mean_return"])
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
    with pytest.raises(records.DiskFull):
        log.write({"env_step": 1000, "mean_return": 2.0})
    monkeypatch.undo()
    assert (tmp_path / "eval.csv").read_bytes() == before


def test_record_digests_name_a_damaged_record_and_truncate_to_drops_later_rows(tmp_path):
    (tmp_path / "config.yaml").write_text("seed: 1\n")
    log = records.CSVLog(tmp_path / "train.csv")
    log.write({"env_step": 1000, "critic_loss": 0.5})
    digests = records.record_digests(tmp_path)  # as a checkpoint at env step 1000 keeps them
    assert digests["eval.csv"] == {"bytes": 0, "sha256": records.hashlib.sha256(b"").hexdigest()}
    log.write({"env_step": 1000, "critic_loss": 0.4})  # logged by the update after the checkpoint
    records.check_record_digests(tmp_path, digests, 1000)  # rows after the checkpoint are no damage
    log.truncate_to(digests["train.csv"]["bytes"])
    assert [r["critic_loss"] for r in records.read_rows(tmp_path / "train.csv")] == ["0.5"]
    (tmp_path / "config.yaml").write_text("seed: 2\n")
    with pytest.raises(ValueError, match=r"config\.yaml: .* differs from what the checkpoint at env step 1000"):
        records.check_record_digests(tmp_path, digests, 1000)
    (tmp_path / "config.yaml").write_text("seed: 1\n")
    (tmp_path / "train.csv").write_bytes((tmp_path / "train.csv").read_bytes()[:10])
    with pytest.raises(ValueError, match=r"train\.csv: .* holds 10 bytes, the checkpoint at env step 1000 recorded"):
        records.check_record_digests(tmp_path, digests, 1000)


def test_meta_json_carries_its_own_digest_and_a_bit_flip_that_keeps_it_json_is_named(tmp_path):
    record = records.RunRecord(tmp_path)
    record.write_meta(status="running", task="cartpole_swingup")
    assert records.read_meta(record.meta_path)["status"] == "running"
    text = record.meta_path.read_text()
    record.meta_path.write_text(text.replace('"running"', '"runnimg"'))  # still JSON
    with pytest.raises(ValueError, match=r"meta\.json is damaged: its fields do not match its own digest"):
        records.read_meta(record.meta_path)
    record.meta_path.write_text('{"status": "finished"}')  # written before the digest existed: read as it is
    assert records.read_meta(record.meta_path) == {"status": "finished"}

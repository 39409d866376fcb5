"""Provenance: a run's `dirty` flag says whether the code differs from the commit, not the records beside it,
and the commits and CPU platforms a run trained under are read from its segments; thread counts from old device
strings."""

import subprocess

from ccfdm.harness import provenance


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
    monkeypatch.setattr(provenance, "PROJECT_ROOT", tmp_path)
    assert provenance.git_state()["dirty"] is False
    for path in ("results/campaign.md", "docs/page.md", "README.md"):  # what a harvest or a docs edit changes
        (tmp_path / path).write_text("b\n")
    assert provenance.git_state()["dirty"] is False
    (tmp_path / "ccfdm/loop.py").write_text("x = 2\n")
    assert provenance.git_state()["dirty"] is True


def test_training_commits_and_platforms_come_from_the_segments_in_order_with_dirty_commits_marked():
    segments = [{"commit": "a" * 40, "dirty": False, "cpu_platform": "AuthenticAMD AVX2 torch 2.13.0+cpu"},
                {"commit": "b" * 40, "dirty": True, "cpu_platform": "GenuineIntel AVX512 torch 2.13.0+cpu"},
                {"commit": "b" * 40, "dirty": False, "cpu_platform": "GenuineIntel AVX512 torch 2.13.0+cpu"}]
    meta = {"commit": "b" * 40, "dirty": False, "cpu_platform": "GenuineIntel AVX512 torch 2.13.0+cpu",
            "segments": segments}
    assert provenance.training_commits(meta) == "aaaaaaaaaa;bbbbbbbbbb (dirty)"
    assert provenance.training_platforms(meta) == ("AuthenticAMD AVX2 torch 2.13.0+cpu;"
                                                "GenuineIntel AVX512 torch 2.13.0+cpu")
    # A run recorded before segments and platforms: its one commit, no platform.
    assert provenance.training_commits({"commit": "c" * 40, "dirty": True}) == "cccccccccc (dirty)"
    assert provenance.training_platforms({"commit": "c" * 40, "segments": [{"commit": "c" * 40}]}) == ""


def test_thread_counts_come_from_the_field_else_from_an_old_device_string():
    assert provenance.run_threads({"threads": 1, "device": "cpu (x86_64, 2 cores, 2 threads)"}) == 1
    assert provenance.run_threads({"device": "cpu (x86_64, 2 cores, 2 threads)"}) == 2
    assert provenance.run_threads({"device": "cuda:0 (NVIDIA H100)"}) is None


def test_the_fingerprint_ignores_the_seed_and_bookkeeping_but_not_what_a_run_computes():
    cfg = {"seed": 1, "run_dir": "a", "agent": {"batch_size": 128}, "compute": {"threads": 1, "chunk": 64}}
    same = {**cfg, "seed": 2, "run_dir": "b", "compute": {"threads": 2, "chunk": 64}}
    assert provenance.config_fingerprint(cfg) == provenance.config_fingerprint(same)
    assert provenance.config_fingerprint(cfg) != provenance.config_fingerprint({**cfg, "agent": {"batch_size": 512}})
    assert provenance.portable_argv([f"run_dir={provenance.PROJECT_ROOT}/results/x", "seed=1"]) == \
        ["run_dir=results/x", "seed=1"]


def test_thread_hours_count_each_launchs_time_to_its_last_checkpoint_times_its_threads():
    meta = {"segments": [
        {"start": "2026-12-19T18:00:00+00:00", "end": "2026-12-19T19:30:00+00:00", "threads": 1},
        {"start": "2026-12-20T00:00:00+00:00", "end": "2026-12-20T00:15:00+00:00", "threads": 2},
        {"start": "2026-12-20T01:00:00+00:00", "end": None, "threads": 1},  # stopped before its first checkpoint
    ]}
    assert provenance.thread_hours(meta) == 1.5 + 0.25 * 2
    assert provenance.thread_hours({}) is None and provenance.thread_hours({"segments": meta["segments"][2:]}) is None
    # a run recorded before segments held their threads: its device string's
    older = {"device": "cpu (x86_64, 2 cores, 2 threads)", "segments": [{k: v for k, v in meta["segments"][0].items()
                                                                         if k != "threads"}]}
    assert provenance.thread_hours(older) == 1.5 * 2

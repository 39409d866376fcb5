"""Provenance: a run's `dirty` flag says whether the code differs from the commit, not the records beside it."""

import subprocess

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

from analysis.curves import main
from analysis import TASKS


def test_curves_write_png_and_pdf(tmp_path, fixture_runs):
    out = tmp_path / "out"
    assert main(["--runs", str(fixture_runs), "--out", str(out)]) == 0
    names = [f"curves_{t}" for t in TASKS] + ["curves_all", "fig3_mean_score"]
    for name in names:
        for ext in ("png", "pdf"):
            path = out / "figures" / f"{name}.{ext}"
            assert path.is_file() and path.stat().st_size > 1000


def test_curves_without_runs(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out"
    assert main(["--runs", str(empty), "--out", str(out), "--format", "png"]) == 0
    assert (out / "figures" / "fig3_mean_score.png").is_file()
    assert (out / "figures" / "curves_cheetah_run.png").is_file()

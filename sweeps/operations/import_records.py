"""`python -m sweeps.operations.import_records <archive> [<archive> ...]`: a GPU window's runs into results/runs,
then the table.

Each archive (sweeps.operations.gpu_window's records-<k>.tar.gz) holds window.json and runs/<task>/<method>/<budget>/
seed<k>/{config.yaml, meta.json, eval.csv, train.csv}. Every run is checked before anything is written:
it finished; its place matches its meta.json; its config is the one the suite builds for that cell (the
fingerprint of the archived config.yaml, the one meta.json records and the one composed from the paper grid
agree); it was trained without extra overrides (a tiny or custom window's runs are not table runs:
--allow-overrides takes them, for another --runs-root); its records hold no absolute path of the window's
scratch; and its cell has no run yet in the runs root. The first problem is one line and exit 2, with
nothing written. Then the records are copied, with their provenance (meta.json's "window": device, driver,
versions, speed levers, concurrent runs), and the table is regenerated (python -m analysis.table).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tarfile
from pathlib import Path, PurePosixPath

from omegaconf import OmegaConf

from ccfdm.harness.provenance import PROJECT_ROOT, config_fingerprint
from ccfdm.harness.run_record import CONFIG_NAME, EVAL_NAME, META_NAME, SMALL_RECORDS, run_dir_for
from sweeps.grid import expand, load_spec
from sweeps.operations.landing import RESULTS_RUNS, land

GRID_SPEC = "paper_grid"  # the cells of the table; its ablation labels name the other methods


class RefusedImport(ValueError):
    pass


def read_archive(path: Path) -> tuple[dict, dict[str, dict[str, bytes]]]:
    """(window.json, {run's relative dir under runs/: {file name: bytes}}); refuses anything but run records."""
    if not path.is_file():
        raise RefusedImport(f"archive: {path} is not a file")
    window, runs = None, {}
    try:
        with tarfile.open(path, "r:gz") as tar:
            for member in tar:
                name = PurePosixPath(member.name)
                if not member.isfile() or name.is_absolute() or ".." in name.parts:
                    raise RefusedImport(f"archive {path.name}: {member.name!r} is not a plain relative file")
                data = tar.extractfile(member).read()
                if str(name) == "window.json":
                    window = json.loads(data)
                elif len(name.parts) == 6 and name.parts[0] == "runs" and name.name in SMALL_RECORDS:
                    runs.setdefault(str(name.parent.relative_to("runs")), {})[name.name] = data
                else:
                    raise RefusedImport(f"archive {path.name}: {member.name!r} is not a run record "
                                        f"(runs/<task>/<method>/<budget>/seed<k>/<{'|'.join(SMALL_RECORDS)}>)")
    except (tarfile.TarError, OSError, EOFError) as err:
        raise RefusedImport(f"archive {path.name}: not a readable tar.gz ({err})") from None
    if window is None:
        raise RefusedImport(f"archive {path.name}: no window.json (not an archive of sweeps.operations.gpu_window)")
    return window, runs


def suite_fingerprint(task: str, method: str, seed: int, env_steps: int, extra_overrides: list[str]) -> str:
    """The config fingerprint of the run the suite builds for this cell (plus the window's extra overrides)."""
    spec = load_spec(GRID_SPEC, tasks=[task], methods=[method], seeds=[seed], budget=env_steps,
                     extra_overrides=list(extra_overrides))
    (cell,) = expand(spec)
    return cell.fingerprint()


def check_run(archive: str, rel: str, files: dict[str, bytes], window: dict, allow_overrides: bool) -> dict:
    """The run's meta.json when it may be imported; RefusedImport naming the first problem otherwise."""
    where = f"archive {archive}: runs/{rel}"
    for name in (CONFIG_NAME, META_NAME, EVAL_NAME):
        if name not in files:
            raise RefusedImport(f"{where}: no {name}")
    meta = json.loads(files[META_NAME])
    if meta.get("status") != "finished":
        raise RefusedImport(f"{where}: status {meta.get('status')!r}, not finished")
    task, method, seed, env_steps = meta.get("task"), meta.get("method"), meta.get("seed"), meta.get("env_steps")
    expected_rel = run_dir_for(".", task, method, int(env_steps), seed)  # the one layout, relative to runs/
    if rel != expected_rel:
        raise RefusedImport(f"{where}: meta.json says {expected_rel}")
    extra = list((meta.get("window") or {}).get("extra_overrides") or [])
    if extra and not allow_overrides:
        raise RefusedImport(f"{where}: trained with extra overrides {' '.join(extra)} (a tiny or custom window), "
                            "not the suite's config; --allow-overrides imports it (into another --runs-root)")
    archived = config_fingerprint(OmegaConf.to_container(OmegaConf.create(files[CONFIG_NAME].decode()), resolve=True))
    try:
        expected = suite_fingerprint(task, method, int(seed), int(env_steps), extra)
    except ValueError as err:
        raise RefusedImport(f"{where}: no cell of the suite: {err}") from None
    if not archived == meta.get("config_fingerprint") == expected:
        raise RefusedImport(f"{where}: config fingerprint {archived} (config.yaml) / {meta.get('config_fingerprint')} "
                            f"(meta.json) is not the suite's {expected} for {task} {method}: a run of another config")
    scratch = window.get("work")
    for name, data in files.items():
        if scratch and scratch in data.decode(errors="replace"):
            raise RefusedImport(f"{where}/{name}: holds the window's scratch path {scratch} (records must be portable)")
    return meta


def import_archives(archives: list[Path], runs_root: Path, allow_overrides: bool = False) -> list[Path]:
    """Check every run of every archive, then write them all; returns the new run dirs."""
    planned: dict[Path, tuple[str, dict]] = {}
    for archive in archives:
        window, runs = read_archive(archive)
        for rel, files in sorted(runs.items()):
            check_run(archive.name, rel, files, window, allow_overrides)
            target = runs_root / rel
            if (target / META_NAME).exists():
                raise RefusedImport(f"archive {archive.name}: {target} already holds a run; nothing was imported")
            if target in planned:
                raise RefusedImport(f"archive {archive.name}: runs/{rel} also comes in {planned[target][0]}; "
                                    "nothing was imported")
            planned[target] = (archive.name, files)
    for target, (_, files) in planned.items():
        assert land(target, files) == "new"  # checked above: no run there
    return list(planned)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("archives", nargs="+", type=Path)
    p.add_argument("--runs-root", type=Path, default=RESULTS_RUNS)
    p.add_argument("--table-out", type=Path, default=None, help="where the table goes (default: results/)")
    p.add_argument("--no-table", action="store_true", help="leave the table as it is")
    p.add_argument("--allow-overrides", action="store_true",
                   help="also import runs trained with extra overrides (tiny windows): not for the table's runs")
    args = p.parse_args(argv)
    runs_root = args.runs_root.resolve()
    if args.allow_overrides and runs_root == RESULTS_RUNS.resolve():
        print("error: --allow-overrides: runs of other configs do not go into results/runs; give --runs-root",
              file=sys.stderr)
        return 2
    try:
        new = import_archives(args.archives, runs_root, args.allow_overrides)
    except RefusedImport as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for run_dir in new:
        print(f"imported {run_dir}")
    if new and not args.no_table:
        table = [sys.executable, "-m", "analysis.table", "--runs", str(runs_root)]
        if args.table_out is not None:
            table += ["--out", str(args.table_out)]
        return subprocess.run(table, cwd=PROJECT_ROOT).returncode
    return 0


if __name__ == "__main__":
    sys.exit(main())

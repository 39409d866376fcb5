"""TensorBoard over run records: events for finished and committed runs from their CSVs, and a local server.

    python -m ccfdm.board events [ROOT ...]          (make board-events; default results/runs)
    python -m ccfdm.board serve [ROOT] [--port 6006] (make board RUNS=<dir>; prints the address)

Running runs write their own events as they train (`train.tensorboard`, on by default); this command gives the
same events to runs that trained without them, so a sweep or `results/runs` can be compared at once.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from omegaconf import OmegaConf

from ccfdm.harness import tensorboard_sink
from ccfdm.harness.run_record import CONFIG_NAME, find_runs


def events(roots: list[Path]) -> int:
    n = 0
    for root in roots:
        for run_dir in find_runs(root):
            path = run_dir / CONFIG_NAME
            config = OmegaConf.to_container(OmegaConf.load(path)) if path.is_file() else {}
            tensorboard_sink.rebuild(run_dir, config).close()
            n += 1
    print(f"wrote TensorBoard events of {n} run(s) under {', '.join(map(str, roots))} "
          f"(<run_dir>/{tensorboard_sink.BOARD_DIR}/); `make board` serves them")
    return 0


def serve(root: Path, port: int) -> int:
    address = f"http://127.0.0.1:{port}/"
    print(f"TensorBoard over {root} at {address} (Ctrl-C stops it; from another machine: "
          f"ssh -L {port}:localhost:{port})", flush=True)
    cmd = [sys.executable, "-m", "tensorboard.main", "--logdir", str(root), "--host", "127.0.0.1", "--port", str(port)]
    try:
        return subprocess.run(cmd).returncode
    except KeyboardInterrupt:
        return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("command", choices=("events", "serve"))
    p.add_argument("roots", nargs="*", type=Path, default=[Path("results/runs")])
    p.add_argument("--port", type=int, default=6006)
    args = p.parse_args(argv)
    if not tensorboard_sink.available():
        print("error: the tensorboard package is not installed (pip install -e .[tensorboard])", file=sys.stderr)
        return 2
    missing = [r for r in args.roots if not r.is_dir()]
    if missing:
        print(f"error: {missing[0]}: no such directory", file=sys.stderr)
        return 2
    if args.command == "events":
        return events(args.roots)
    if len(args.roots) != 1:
        print("error: serve: one runs root", file=sys.stderr)
        return 2
    return serve(args.roots[0], args.port)


if __name__ == "__main__":
    sys.exit(main())

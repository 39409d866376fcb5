"""The committed runs' final Rerun recordings checked (`make check-results`): each at most
FINAL_RECORDING_MAX_BYTES, of the run's final networks, with the commit it was recorded at, and, where it replays
the last evaluation's first episode, that episode's return as eval.csv has it.

    python -m analysis.recordings [results/runs]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ccfdm.harness.recordings import final_recording_problems
from ccfdm.harness.run_record import FINAL_RECORDING, find_runs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", nargs="?", type=Path, default=Path("results/runs"))
    args = p.parse_args(argv)
    runs = [r for r in find_runs(args.root) if (r / FINAL_RECORDING).exists()]
    problems = [problem for run in runs for problem in final_recording_problems(run)]
    for problem in problems:
        print(problem, file=sys.stderr)
    if problems:
        return 1
    print(f"{args.root}: {len(runs)} final recordings checked (size, networks, commit, replayed return)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The training command: `python -m ccfdm.train agent=<name> task=<task> seed=<n> env_steps=<budget> run_dir=<path>`.

Validates the command line (one line, exit 2, on bad input), then runs the one training loop
(`ccfdm.harness.loop`). Re-running the same command with the same run_dir resumes the run exactly from its last
checkpoint; a finished run is left as it is. Exit codes: 0 finished, 1 failed (a non-finite loss), 2 bad input,
3 stopped as asked (<run_dir>/STOP, checkpointed).
"""

from __future__ import annotations

import os
import sys

import hydra
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from ccfdm.harness import cfg as config_lib
from ccfdm.harness.cfg import ConfigError
from ccfdm.harness.loop import RunFailed, RunStopped, run


def check_command_line(args: list[str]) -> str | None:
    """An unknown agent or key as one line (Hydra's own report is several, with exit 1); None if it composes.
    Hydra's flags (--help, -m, ...) and hydra.* overrides are left to Hydra."""
    if any(a.startswith("-") or a.lstrip("+~").startswith("hydra") for a in args):
        return None
    try:
        config_lib.compose(args)
    except ValueError as err:
        return str(err)
    except (HydraException, OmegaConfBaseException) as err:
        lines = [line.strip() for line in str(err).splitlines() if line.strip()]
        return "; ".join(lines[:3])
    return None


def main() -> None:
    problem = check_command_line(sys.argv[1:])
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        sys.exit(2)

    @hydra.main(config_path="config", config_name="config", version_base="1.3")
    def _main(cfg: DictConfig) -> None:
        try:
            record = run(cfg)
        except ConfigError as err:
            print(f"error: {err}", file=sys.stderr)
            sys.exit(2)
        except RunFailed as err:  # a non-finite loss: recorded in meta.json, the last good checkpoint kept
            print(f"error: {err}", file=sys.stderr)
            sys.exit(1)
        except RunStopped as err:
            print(f"{cfg.run_dir}: {err}", file=sys.stderr)
            sys.exit(3)
        print(record.dir)

    _main()


if __name__ == "__main__":
    os.environ.setdefault("HYDRA_FULL_ERROR", "0")
    main()

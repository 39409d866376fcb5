"""The training command: `python -m ccfdm.train agent=<name> task=<task> seed=<n> env_steps=<budget> run_dir=<path>`.

Validates the command line (one line, exit 2, on bad input), then runs the one training loop
(`ccfdm.harness.loop`). Re-running the same command with the same run_dir resumes the run exactly from its last
checkpoint; a finished run is left as it is. Exit codes: 0 finished, 1 failed (a non-finite loss), 2 bad input,
3 stopped as asked (<run_dir>/STOP, checkpointed), 4 no space left (the previous checkpoint intact), 130 / 143
interrupted by SIGINT / SIGTERM (the last checkpoint kept).
"""

from __future__ import annotations

import os
import signal
import sys

from ccfdm.harness import interrupts

# The heavy imports wait inside train_command, after main defers the signals: a SIGTERM or Ctrl-C while torch
# and dm_control load is one line too.


def check_command_line(args: list[str]) -> str | None:
    """An unknown agent or key as one line (Hydra's own report is several, with exit 1); None if it composes.
    Hydra's flags (--help, -m, ...) and hydra.* overrides are left to Hydra."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from ccfdm.harness.hydra_config import compose

    if any(a.startswith("-") or a.lstrip("+~").startswith("hydra") for a in args):
        return None
    try:
        compose(args)
    except ValueError as err:
        return str(err)
    except (HydraException, OmegaConfBaseException) as err:
        lines = [line.strip() for line in str(err).splitlines() if line.strip()]
        return "; ".join(lines[:3])
    return None


def exit_code(cause: str) -> int:
    return 128 + (signal.SIGTERM if "SIGTERM" in cause else signal.SIGINT)


def train_command() -> None:
    import hydra
    from omegaconf import DictConfig

    from ccfdm.harness.loop import RunFailed, RunInterrupted, RunOutOfSpace, RunStopped, run
    from ccfdm.harness.validation import ConfigError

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
        except RunOutOfSpace as err:  # status interrupted, the previous checkpoint intact
            print(f"error: {err}", file=sys.stderr)
            sys.exit(RunOutOfSpace.exit_code)
        except RunFailed as err:  # a non-finite loss: recorded in meta.json, the last good checkpoint kept
            print(f"error: {err}", file=sys.stderr)
            sys.exit(1)
        except RunStopped as err:
            print(f"{cfg.run_dir}: {err}", file=sys.stderr)
            sys.exit(3)
        except RunInterrupted as err:  # SIGTERM, SIGINT while training: one line, no traceback
            print(f"{cfg.run_dir}: {err}", file=sys.stderr)
            sys.exit(exit_code(str(err)))
        print(record.dir)

    _main()


def main() -> None:
    # SIGTERM (Slurm's, the campaign's) and SIGINT wait for the loop's next safe point (ccfdm.harness.interrupts),
    # which records the run as "interrupted"; Python's default for SIGTERM would end it at once, at "running".
    interrupts.defer()
    try:
        train_command()
    except KeyboardInterrupt as err:  # a second signal before training reached a safe point: nothing was written
        cause = str(err) or "SIGINT"
        print(f"interrupted by {cause} before training started; nothing was recorded", file=sys.stderr)
        sys.exit(exit_code(cause))
    finally:
        interrupts.restore()


if __name__ == "__main__":
    os.environ.setdefault("HYDRA_FULL_ERROR", "0")
    main()

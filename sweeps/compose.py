"""The suite's config composed for a sweep's cells, also from inside a running Hydra app (a sweep job)."""

from __future__ import annotations

from pathlib import Path

from hydra.core.global_hydra import GlobalHydra
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException

from ccfdm.harness.hydra_config import compose

SWEEPS_DIR = Path(__file__).resolve().parent


def compose_run(overrides: list[str]) -> DictConfig:
    """`ccfdm.harness.hydra_config.compose(overrides)`, also from inside a running Hydra app (a sweep job).

    Hydra's compose API refuses to initialise while an app holds GlobalHydra, so the app's
    instance is set aside for the call and put back afterwards. Hydra's own override errors
    (an unknown key, a bad value) come back as ValueError."""
    gh = GlobalHydra.instance()
    saved = gh.hydra
    gh.clear()
    try:
        return compose(overrides)
    except (HydraException, OmegaConfBaseException) as err:
        raise ValueError(f"overrides {' '.join(overrides)}: {str(err).splitlines()[0]}") from None
    finally:
        gh.clear()
        if saved is not None:
            gh.initialize(saved)

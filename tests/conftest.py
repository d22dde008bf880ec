"""Shared fixtures: data files (skipped with a reason when unavailable) and converted models."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from cfmest.data import data_path  # noqa: E402
from cfmest.errors import DataNotFoundError  # noqa: E402

GAIT = "opensim-gait2354-subject01"
HAMNER = "opensim-hamner-subject02-run"
TENDOF = "opensim-gait10dof18musc-subject01"


def need(relpath: str) -> Path:
    """Path of a data file, or skip the test saying why it is unavailable."""
    try:
        return data_path(relpath)
    except DataNotFoundError as exc:
        pytest.skip(f"data unavailable: {exc}")


@pytest.fixture(scope="session")
def gait_adjusted():
    from cfmest.model.model import Model

    return Model.from_osim(need(f"{GAIT}/subject01_simbody_adjusted.osim"))


@pytest.fixture(scope="session")
def gait_scaled():
    from cfmest.model.model import Model

    return Model.from_osim(need(f"{GAIT}/subject01_simbody.osim"))


@pytest.fixture(scope="session")
def human():
    from cfmest.model.model import Model

    return Model.human()

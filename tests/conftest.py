"""Shared fixtures: data files (skipped with a reason when unavailable, or failed when the environment
variable ``CFMEST_REQUIRE_DATA`` is set, as CI does) and converted models."""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
# the model cache (cfmest.model.cache) of this test session in a folder of its own, never the user's
os.environ.setdefault("CFMEST_CACHE_DIR", __import__("tempfile").mkdtemp(prefix="cfmest-test-cache-"))

from cfmest.data import data_path  # noqa: E402
from cfmest.errors import DataNotFoundError  # noqa: E402

GAIT = "opensim-gait2354-subject01"
HAMNER = "opensim-hamner-subject02-run"
TENDOF = "opensim-gait10dof18musc-subject01"


#: ``CFMEST_REQUIRE_DATA=1`` (set by .ci/run): a test whose data are missing fails instead of skipping,
#: so that a suite without its data cannot pass on skips
REQUIRE_DATA = os.environ.get("CFMEST_REQUIRE_DATA", "").strip().lower() not in ("", "0", "no", "false")


def no_data(exc: Exception):
    """Skip the test because its data are unavailable (``exc`` says why), or fail it under
    ``CFMEST_REQUIRE_DATA``."""
    if REQUIRE_DATA:
        pytest.fail(f"data unavailable and CFMEST_REQUIRE_DATA is set: {exc}", pytrace=False)
    pytest.skip(f"data unavailable: {exc}")


def need(relpath: str) -> Path:
    """Path of a data file, or skip the test saying why it is unavailable (:func:`no_data`)."""
    try:
        return data_path(relpath)
    except DataNotFoundError as exc:
        no_data(exc)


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

"""``CFMEST_REQUIRE_DATA`` (set by .ci/run): a test whose data are missing fails instead of skipping,
so that a CI run without the shared data cannot pass on skips (issue 20)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).parent
MISSING = "opensim-gait2354-subject01/no_such_file.mot"  #: a data file that data_path cannot find


@pytest.mark.parametrize("value, outcome", [("1", "1 failed"), ("", "1 skipped"), ("0", "1 skipped")])
def test_missing_data_skip_or_fail(tmp_path, value, outcome):
    """A test calling ``need`` on a file that cannot be found, run by pytest with and without the variable."""
    (tmp_path / "test_probe.py").write_text(f"from conftest import need\n\n\ndef test_probe():\n    need({MISSING!r})\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
           "CFMEST_REQUIRE_DATA": value}
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--rootdir", str(tmp_path),
                        str(tmp_path / "test_probe.py")], capture_output=True, text=True, env=env, cwd=tmp_path)
    assert outcome in r.stdout, r.stdout + r.stderr
    if value == "1":
        assert "CFMEST_REQUIRE_DATA" in r.stdout and "no_such_file.mot" in r.stdout


def test_ci_requires_the_data():
    ci = (TESTS.parent / ".ci" / "run").read_text()
    assert "export CFMEST_REQUIRE_DATA=1" in ci

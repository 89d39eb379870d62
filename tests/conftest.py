"""Shared fixtures: the default scenario, and scenario files to break on purpose.

The suite runs on two pytest-xdist workers (pyproject's addopts). Each is pinned to
one thread per library, as every parallel run here is (`PINNED_THREADS` of
`ramo_drake.application.evaluation`): set before numpy, numba or open3d are loaded,
so their pools start at one thread, and two workers on two cores do not spin against
each other.
"""

import os

for _name in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS", "OPENBLAS_NUM_THREADS",
              "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from ramo_drake.config.scenario import DEFAULT_SCENARIO, load_scenario  # noqa: E402


@pytest.fixture(scope="session")
def default_scenario():
    return load_scenario(DEFAULT_SCENARIO)


@pytest.fixture
def scenario_file(tmp_path):
    """Writes a copy of the default scenario with text replaced; returns its path."""

    def make(old: str = "", new: str = "", *, append: str = "") -> Path:
        text = DEFAULT_SCENARIO.read_text()
        if old:
            assert old in text, f"test setup: {old!r} not in the default scenario"
            text = text.replace(old, new, 1)
        path = tmp_path / "scenario.yaml"
        path.write_text(text + append)
        return path

    return make

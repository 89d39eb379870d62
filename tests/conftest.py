"""Shared fixtures: the default scenario, and scenario files to break on purpose."""

from pathlib import Path

import pytest

from ramo_drake.scenario import DEFAULT_SCENARIO, load_scenario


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

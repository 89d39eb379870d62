"""`--set FIELD=VALUE`: a scenario field changed by its dotted path, checked like the
scenario file itself, so that variants of one scenario can be compared."""

from __future__ import annotations

import typing

from pydrake.common.yaml import yaml_load_data, yaml_load_typed

from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.scenario import LoadedScenario, Scenario, check_scenario
from ramo_drake.config.yaml_io import check_raw


def parse_assignment(text: str) -> typing.Tuple[typing.List[str], object]:
    """'controller.nominal_sdot=0.5' -> (['controller', 'nominal_sdot'], 0.5); the
    value is read as YAML (a number, a string, a list, a mapping)."""
    field, sep, value = text.partition("=")
    path = field.strip().split(".")
    if not sep or not all(path):
        raise RamoInputError(f"--set {text}: expected FIELD=VALUE with FIELD a dotted path, "
                             f"e.g. controller.nominal_sdot=0.5")
    try:
        parsed = yaml_load_data(f"value: {value}")["value"]
    except Exception as e:  # the YAML parser's message says what it could not read
        raise RamoInputError(f"--set {text}: the value is not valid YAML: {e}") from None
    return path, parsed


def with_overrides(loaded: LoadedScenario, assignments: typing.Sequence[str]) -> LoadedScenario:
    """A copy of `loaded` with each FIELD=VALUE applied in turn, checked as a whole."""
    if not assignments:
        return loaded
    scenario = loaded.scenario
    for text in assignments:
        path, value = parse_assignment(text)
        document: dict = {}
        node = document
        for key in path[:-1]:
            node = node.setdefault(key, {})
        node[path[-1]] = value
        check_raw(document, Scenario, f"--set {text}")
        try:
            scenario = yaml_load_typed(schema=Scenario, data=_dump(document),
                                       defaults=scenario)
        except (RuntimeError, ValueError, TypeError, KeyError) as e:
            raise RamoInputError(f"--set {text}: {e}") from None
    source = f"{loaded.source} with --set {' '.join(assignments)}"
    return check_scenario(scenario, source=source, base_dir=loaded.base_dir)


def _dump(document: dict) -> str:
    from pydrake.common.yaml import yaml_dump

    return yaml_dump(document)

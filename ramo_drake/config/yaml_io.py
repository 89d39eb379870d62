"""Typed YAML in and out, with errors that name the file and the field.

Drake's `yaml_load_typed` does the loading. Its messages for a value of the wrong type
("invalid literal for int() with base 10: 'abc'") do not say where the value was, so
before loading, the raw document is checked against the dataclass schema: unknown
fields and scalars of the wrong type are reported with their dotted path, e.g.
``diagrams/x.yaml: clutter.seed: expected an integer, got 'abc'``. Drake's own config
structs (cameras, plant, simulator) are left to Drake's checks.
"""

from __future__ import annotations

import dataclasses as dc
import types
import typing
from pathlib import Path

from pydrake.common.yaml import yaml_dump_typed, yaml_load_data, yaml_load_typed

from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.files import write_text_atomically

_SCALAR_NAMES = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}


def load_typed_yaml(path: Path | str, schema: type):
    """Loads `path` into a new `schema` instance; a bad file raises RamoInputError."""
    path = Path(path)
    if not path.is_file():
        raise RamoInputError(f"{path}: no such file")
    text = path.read_text()
    try:
        raw = yaml_load_data(text)
    except Exception as e:  # The YAML parser's own message says line and column.
        raise RamoInputError(f"{path}: not valid YAML: {e}") from None
    if raw is None:
        raw = {}
    _check(raw, schema, "", path)
    try:
        return yaml_load_typed(schema=schema, data=text)
    except (RuntimeError, ValueError, TypeError, KeyError) as e:
        raise RamoInputError(f"{path}: {e}") from None


def dump_typed_yaml(value, path: Path | str, *, overwrite: bool = False) -> None:
    """Writes `value` as typed YAML, atomically; refuses to replace a file unless told."""
    write_text_atomically(path, yaml_dump_typed(value), overwrite=overwrite)


def check_raw(raw, schema: type, source: str) -> None:
    """Raises RamoInputError, naming `source` and the dotted field, at the first value of
    the raw YAML data `raw` that `schema` cannot hold."""
    _check(raw, schema, "", source)


def _check(raw, schema, where: str, path: Path) -> None:
    """Raises RamoInputError at the first value of `raw` that `schema` cannot hold."""
    origin = typing.get_origin(schema)
    args = typing.get_args(schema)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if raw is None and len(options) < len(args):
            return
        if len(options) == 1:
            return _check(raw, options[0], where, path)
        tag = raw.get("_tag", "") if isinstance(raw, dict) else ""
        by_tag = {f"!{o.__name__}": o for o in options if dc.is_dataclass(o)}
        if tag in by_tag:
            return _check(raw, by_tag[tag], where, path)
        if by_tag and not tag:
            return _check(raw, options[0], where, path)  # Drake takes the first option.
        if by_tag:
            raise RamoInputError(
                f"{path}: {where}: unknown type tag '{tag}'; expected one of "
                f"{', '.join(sorted(by_tag))}")
        return
    if origin in (list, typing.List):
        if not isinstance(raw, list):
            raise RamoInputError(f"{path}: {where}: expected a list, got {raw!r}")
        for i, item in enumerate(raw):
            _check(item, args[0], f"{where}[{i}]", path)
        return
    if origin in (dict, typing.Dict):
        if not isinstance(raw, dict):
            raise RamoInputError(f"{path}: {where}: expected a mapping, got {raw!r}")
        for key, item in raw.items():
            _check(item, args[1], _join(where, str(key)), path)
        return
    if dc.is_dataclass(schema):
        if not isinstance(raw, dict):
            raise RamoInputError(
                f"{path}: {where or 'top level'}: expected a mapping of fields, got {raw!r}")
        fields = {f.name: f for f in dc.fields(schema)}
        hints = typing.get_type_hints(schema)
        for key, item in raw.items():
            if key == "_tag":
                continue
            if key not in fields:
                raise RamoInputError(
                    f"{path}: {_join(where, key)}: unknown field; expected one of "
                    f"{', '.join(fields)}")
            _check(item, hints[key], _join(where, key), path)
        return
    if schema in _SCALAR_NAMES:
        ok = isinstance(raw, schema) and not (schema is not bool and isinstance(raw, bool))
        if schema is float and isinstance(raw, int) and not isinstance(raw, bool):
            ok = True
        if not ok:
            raise RamoInputError(
                f"{path}: {where}: expected {_SCALAR_NAMES[schema]}, got {raw!r}")
    # Anything else (Drake's bound config structs) is checked by yaml_load_typed.


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key

"""ramo-drake: Reactive Approach Motions (RAMo) for suction bin picking, on Drake.

The subpackages follow the data flow, and each imports only those before it:
`config` -> `geometry` -> `learning` -> `cell` -> `perception` -> `control` ->
`visualization` -> `application`, and the command line (`cli`) over all of them.

The names most programs start from are importable from here, loaded on first use so
that importing one layer does not load the others.
"""

import importlib
import typing

__version__ = "0.1.0"

_PUBLIC = {
    "load_scenario": "ramo_drake.config.scenario",
    "MotionModel": "ramo_drake.learning.motion_model",
    "ReactiveController": "ramo_drake.control.controller",
    "MakeRamoStation": "ramo_drake.application.commanders",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str) -> typing.Any:
    if name in _PUBLIC:
        return getattr(importlib.import_module(_PUBLIC[name]), name)
    raise AttributeError(f"module 'ramo_drake' has no attribute {name!r}")


def __dir__() -> typing.List[str]:
    return sorted(list(globals()) + __all__)

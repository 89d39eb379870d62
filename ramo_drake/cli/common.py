"""What the `ramo-drake` sub-commands share: loading a scenario with the command
line's seed and overrides, refusing to overwrite, the demonstrations' sampling."""

import typing
from pathlib import Path

from ramo_drake.config.errors import RamoInputError
from ramo_drake.config.overrides import with_overrides
from ramo_drake.config.scenario import LoadedScenario, load_scenario, with_seed

# Recorded tool trajectories are sampled at this period (s).
RECORD_PERIOD = 0.01


def refuse_existing(*paths: typing.Optional[Path], hint: str = "") -> None:
    """Stops before any work if an output would replace a file the user has."""
    for path in paths:
        if path is not None and path.exists():
            raise RamoInputError(
                f"{path}: exists already; choose another name or remove it{hint}")


def load(args) -> LoadedScenario:
    """The scenario of `args.scenario`, with its `--set` overrides and `--seed`."""
    loaded = with_overrides(load_scenario(args.scenario), getattr(args, "set", []))
    return loaded if args.seed is None else with_seed(loaded, args.seed)


def require_positive_duration(duration: float) -> None:
    """Refuses a --duration that is not a positive number of seconds."""
    if not duration > 0:
        raise RamoInputError(f"--duration: expected a positive number of seconds, got {duration}")


def save_demo(run, path: Path, source: str) -> None:
    """Writes the run's recorded tool trajectory as a demonstration at `path`."""
    from ramo_drake.learning.demonstrations import save_demonstration

    demo = run.recorded_demonstration(source)
    save_demonstration(demo, path)
    print(f"Demonstration of {demo.duration:.2f} s ({len(demo.t)} samples): {path}")

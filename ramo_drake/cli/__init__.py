"""The `ramo-drake` command: simulate | settle | diagram | teleop | synthesize-demos |
learn | bench.

The only place that parses arguments. A mistake of the user's (a bad scenario, a
missing file, a refused overwrite) ends with a one-line message and exit code 2.
"""

import sys
import typing

from ramo_drake.cell.guard import EXIT_DIVERGED, SimulationDiverged
from ramo_drake.cli.parser import make_parser
from ramo_drake.config.errors import RamoInputError

EXIT_USER_ERROR = 2


def main(argv: typing.Optional[typing.Sequence[str]] = None) -> int:
    """Runs the command line `argv` (default: sys.argv[1:]); returns the exit code."""
    parser = make_parser()
    args = parser.parse_args(argv)
    try:
        return args.run(args) or 0
    except RamoInputError as e:
        print(f"ramo-drake: error: {e}", file=sys.stderr)
        return EXIT_USER_ERROR
    except SimulationDiverged as e:
        print(f"ramo-drake: stopped: {e}", file=sys.stderr)
        return EXIT_DIVERGED


def main_entry() -> None:
    """The console script: exits with `main`'s code."""
    sys.exit(main())

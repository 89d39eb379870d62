"""Times the camera point-cloud source: two 640 x 480 depth cameras of the default
scenario to one cropped, thinned, self-filtered cloud in the world frame.

Reports the median and 99th percentile of one refresh in milliseconds, without and
with the cameras' rendering, and the number of points out, as JSON (stdout, and
`--json FILE` if given).

    .venv/bin/python benchmarks/bench_perception.py [--scenario FILE] [--repeats 30] [--json out.json]
"""

import argparse
import json
from pathlib import Path

from ramo_drake.application.bench_perception import benchmark_perception
from ramo_drake.config.files import write_text_atomically
from ramo_drake.config.scenario import DEFAULT_SCENARIO, load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--json", type=Path, help="also write the result to this file")
    args = parser.parse_args()
    result = benchmark_perception(load_scenario(args.scenario), repeats=args.repeats)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        write_text_atomically(args.json, text + "\n")


if __name__ == "__main__":
    main()

"""`saguri info RUN.mcap`: what a run file holds (like ``ros2 bag info``)."""

from __future__ import annotations

import argparse
import json

HELP = """Summarise a run file (all its parts): files, start, end and duration, every channel
(key, message type, schema, count, rate, bytes), the run's metadata (run id, robot, model,
seed, versions), the attached models, and per episode the object, the actions in order and
how it ended. Every chunk's CRC is checked while reading.

example:
  saguri info runs/demo_20250101t120000z.mcap
  saguri info runs/RUN.mcap --json | jq '.episodes[] | .end'
"""


def register(sub) -> None:
    p = sub.add_parser("info", help="summarise a run file (like ros2 bag info)",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", metavar="RUN.mcap", help="run file (later parts are read too)")
    p.add_argument("--json", action="store_true", help="the summary as one JSON document")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from services.inspect.runinfo import format_info, run_info

    info = run_info(args.run)  # a RunFileError is one error line, exit code 2
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0

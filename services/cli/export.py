"""`saguri export RUN.mcap --to foxglove OUT.mcap`: a run file for other tools."""

from __future__ import annotations

import argparse
import sys

HELP = """Convert a run file (all its parts) into an MCAP file Foxglove decodes: JSON
messages with JSON Schemas on topics /<robot>/<kind>/... (beliefs with posterior[k],
map_probability and entropy; decisions with gains.<action>.value and remaining.value, so they
plot), camera frames as foxglove.RawImage on /<robot>/camera/<action>/view<i>, decisions and
episode boundaries as foxglove.Log on /<robot>/log, the run's metadata copied.

example:
  saguri export runs/RUN.mcap --to foxglove runs/RUN.foxglove.mcap
"""


def register(sub) -> None:
    p = sub.add_parser("export", help="convert a run file for Foxglove",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", metavar="RUN.mcap")
    p.add_argument("--to", required=True, choices=["foxglove"], help="target tool")
    p.add_argument("out", metavar="OUT.mcap")
    p.add_argument("--overwrite", action="store_true", help="replace OUT if it exists")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from services.export.foxglove import export_foxglove
    from shared.errors import UsageError

    try:  # a RunFileError is one error line, exit code 2
        counts = export_foxglove(args.run, args.out, args.overwrite)
    except FileExistsError as e:
        raise UsageError(f"export: {e}") from None
    print(f"saguri export: wrote {args.out}: {counts['json']} JSON messages, "
          f"{counts['image']} camera frames, {counts['log']} log lines"
          + (f", {counts['rejected']} undecodable skipped" if counts["rejected"] else ""),
          file=sys.stderr)
    return 0

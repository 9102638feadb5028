"""`saguri view RUN`: open a run (.mcap) or a rerun recording (.rrd) in rerun's viewer."""

from __future__ import annotations

import argparse

HELP = """Open a run in rerun's viewer (this environment's `rerun` binary, analytics off). A
.rrd opens as it is; a .mcap run is first converted into the live viewer's views. --web serves
the web viewer over HTTP instead (for a headless host: open the printed address).

examples:
  saguri view runs/RUN.rrd
  saguri view runs/RUN.mcap --web --web-port 9090
"""


def register(sub) -> None:
    p = sub.add_parser("view", help="open a run (.mcap or .rrd) in rerun's viewer",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", metavar="RUN", help="runs/<run-id>.mcap or .rrd")
    p.add_argument("--web", action="store_true", help="serve the web viewer instead")
    p.add_argument("--port", type=int, default=9876, help="gRPC port with --web (9876)")
    p.add_argument("--web-port", type=int, default=9090, help="HTTP port with --web (9090)")
    p.add_argument("--bind", default="127.0.0.1", help="address of both (127.0.0.1)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from services.nodes.viewer.open_run import view

    return view(args.run, args.web, args.port, args.web_port, args.bind)

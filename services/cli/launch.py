"""`saguri launch deploy/<spec>.toml`: start a deployment's processes and supervise them."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("launch", help="start the processes of a launch spec (deploy/*.toml)",
                       description="Start every process of a launch spec with subprocess, wait "
                       "for each to be ready\n(its liveliness token), stream logs with a [name] "
                       "prefix, restart crashed ones with\nbackoff, stop all on Ctrl-C/SIGTERM."
                       "\n\nexamples:\n  saguri launch deploy/local.toml\n"
                       "  saguri launch deploy/local.toml port:=7450 robot:=arm1\n"
                       "  saguri launch deploy/planner.toml --connect tls/robot.local:7448",
                       formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("spec", help="launch spec, e.g. deploy/local.toml")
    p.add_argument("assignments", nargs="*", metavar="NAME:=VALUE",
                   help="launch arguments the spec declares in [args], e.g. port:=7450 "
                   "robot:=arm1")
    p.add_argument("--only", action="append", default=[], metavar="NAME",
                   help="start only these processes of the spec (repeatable)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="SECTION.KEY=VAL",
                   help="configuration override passed to every `saguri run` process")
    p.add_argument("--connect", metavar="ENDPOINT",
                   help="router endpoint instead of the spec's (e.g. tls/robot.local:7448)")
    p.add_argument("--ready-timeout", type=float, default=None, metavar="S",
                   help="seconds to wait for each process to be ready (default: the spec's)")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="print every process's command line (quoted for a shell)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from services.launcher import launch
    from services.launcher.spec_args import parse_assignments

    return launch(args.spec, only=args.only, sets=args.sets, ready_timeout=args.ready_timeout,
                  connect=args.connect, verbose=args.verbose,
                  args=parse_assignments(args.assignments))

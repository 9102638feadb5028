"""`saguri launch deploy/<spec>.toml`: start a deployment's processes and supervise them."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("launch", help="start the processes of a launch spec (deploy/*.toml)",
                       description="Start every process of a launch spec with subprocess, wait "
                       "for each to be ready (its liveliness token), stream logs with a [name] "
                       "prefix, restart crashed ones with backoff, stop all on Ctrl-C/SIGTERM.")
    p.add_argument("spec", help="launch spec, e.g. deploy/local.toml")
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

    return launch(args.spec, only=args.only, sets=args.sets, ready_timeout=args.ready_timeout,
                  connect=args.connect, verbose=args.verbose)

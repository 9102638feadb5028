"""`saguri replay RUN.mcap`: re-publish, re-evaluate or convert a recorded run.

    --mode bus          re-publish the original bytes at the recorded pace (--speed; 0 = as
                        fast as possible), optionally only --keys, so live services downstream
                        receive them as from the robot
    --mode closed-loop  the agent (current model and planner settings) against a world that
                        answers each action from the recording; divergence is reported
    --mode offline      no bus: recompute every belief and decision from the recorded bags;
                        every step that differs from the recording is reported
    --to-rrd OUT.rrd    convert the run into a rerun recording with the live viewer's views

The agent's configuration is the run's recorded one < --config < --set; the model is
--model, else the configured model file if it is the recorded one, else the model attached
to the run. Exit code: 0 when the replay reproduced the recording, 1 when it did not, 2 (one
``saguri: error:`` line) when it could not run.
"""

from __future__ import annotations

import json
import sys

from shared.errors import UsageError
from shared.recording import RunReader

MODES = ("bus", "closed-loop", "offline")


def register(sub) -> None:
    p = sub.add_parser("replay", help="replay a recorded run (bus, closed loop, offline) or "
                       "convert it to a rerun .rrd", description=__doc__.split("\n\n")[1],
                       formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    p.add_argument("run", help="run file (runs/<run-id>.mcap); later parts are read too")
    p.add_argument("--mode", choices=MODES, help="what to do with the run")
    p.add_argument("--to-rrd", metavar="OUT.rrd", help="write a rerun recording of the run")
    p.add_argument("--wait", type=float, default=2.0,
                   help="bus mode: seconds to wait for subscribers of the run's keys (2)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="bus mode: pace factor of the recorded timing (0: as fast as possible)")
    p.add_argument("--keys", action="append", default=[], metavar="KEYEXPR",
                   help="bus mode: only these key expressions (repeatable), e.g. "
                   "'saguri/@v1/*/raw/*'")
    p.add_argument("--model", metavar="DIR|FILE", help="model for closed-loop/offline")
    p.add_argument("--json", metavar="OUT.json", help="write the replay report as JSON")
    g = p.add_argument_group("configuration and zenoh (the replay is a zenoh client)")
    g.add_argument("--config", "-c", metavar="FILE", help="TOML configuration file")
    g.add_argument("--set", dest="sets", action="append", default=[],
                   metavar="SECTION.KEY=VAL", help="override one configuration value")
    g.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="bus mode: router endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    g.add_argument("--cfg", action="append", default=[], metavar="KEY:VALUE",
                   help="bus mode: zenoh config insert, VALUE in JSON5")
    p.set_defaults(func=_run)


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _bus_mode(args, reader) -> int:
    from services.replay.publish import replay_on_bus
    from shared.config import ServiceConfig, load_config

    cfg = load_config(ServiceConfig, args.config, [s for s in args.sets
                                                   if s.startswith("bus.")])
    cfg.bus.mode = "client"
    if args.connect:
        cfg.bus.connect = list(args.connect)
    cfg.bus.cfg += list(args.cfg)
    out = replay_on_bus(reader, cfg.bus, args.keys or None, args.wait, args.speed)
    if out["unmatched"]:
        _say(f"replay: no subscriber after {args.wait} s for: {', '.join(out['unmatched'])}")
    _say(f"replay: published {out['sent']} messages in {out['seconds']:.2f} s"
         + (f" ({out['skipped']} off-contract skipped)" if out["skipped"] else ""))
    return 0


def _evaluate(args, reader) -> int:
    from services.replay.evaluate import evaluate_run

    report = evaluate_run(reader, args.mode, args.config, args.sets, args.model)
    for line in report.lines():
        print(line)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(report.to_json(), fh, indent=2, default=str)
    return 0 if report.ok else 1


def _run(args) -> int:
    if not args.mode and not args.to_rrd:
        raise UsageError("replay: give --mode bus|closed-loop|offline and/or --to-rrd OUT.rrd")
    reader = RunReader(args.run)
    if reader.truncated:
        _say(f"replay: warning: {reader.truncated}")
    code = 0
    if args.to_rrd:
        from services.nodes.viewer.convert import to_rrd

        run_id = str(reader.meta.get("run_id") or "replay")
        counts = to_rrd(reader.records(), args.to_rrd, run_id)
        rows = sum(v for k, v in counts.items() if k not in ("rejected", "images_skipped"))
        _say(f"replay: wrote {args.to_rrd} ({rows} rows, {counts.get('rejected', 0)} "
             "rejected)")
    if args.mode == "bus":
        code = _bus_mode(args, reader)
    elif args.mode:
        code = _evaluate(args, reader)
    return code

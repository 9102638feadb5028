"""`saguri ls`, `saguri echo`, `saguri hz`: what is live on the bus (parsing and printing;
the work is in ``services.inspect.live``)."""

from __future__ import annotations

import argparse
import json
import sys
import time

from shared.bus.args import add_bus_arguments, config_from_args
from shared.errors import UsageError

LS_HELP = """List the services alive on the bus (their liveliness tokens) with their latest
heartbeat: state, model id, uptime, heartbeat age and counters.

example:
  saguri ls --connect tcp/127.0.0.1:7447
  saguri ls --robot sim --json
"""

ECHO_HELP = """Print the messages published on a key expression, one JSON line each:
{"key", "received_ns", "message"}. Arrays of more than --max-items elements are summarised
(dtype, shape, min, max, mean). A KEY_EXPR not starting with saguri/ is relative to the robot's
keys (--robot, default every robot). A payload that does not validate is printed with its
"error"; --raw prints every payload as plain msgpack (bytes as base64) without the contract.

examples:
  saguri echo belief -n 1                    # saguri/@v1/*/belief
  saguri echo 'features/*' --robot sim
  saguri echo 'saguri/@v1/sim/decision' --raw
"""

HZ_HELP = """Measure the publication rate of every key matching KEY_EXPR (receive times
over a sliding window), printed every --period seconds; with -n or --duration, once at the end.

examples:
  saguri hz 'status/*'
  saguri hz decision --robot sim -n 20 --json
"""


def register(sub) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    p = sub.add_parser("ls", help="list live services with their status (like ros2 node list)",
                       description=LS_HELP, formatter_class=fmt)
    p.add_argument("--robot", help="only this robot (default: every robot)")
    p.add_argument("--wait", type=float, default=3.0, metavar="S",
                   help="seconds to wait for every service's heartbeat (default 3)")
    p.add_argument("--json", action="store_true", help="one JSON document")
    add_bus_arguments(p)
    p.set_defaults(func=_ls)

    p = sub.add_parser("echo", help="print the messages on a key expression as JSON lines",
                       description=ECHO_HELP, formatter_class=fmt)
    p.add_argument("key_expr", metavar="KEY_EXPR")
    p.add_argument("--robot", help="robot of a relative KEY_EXPR (default: every robot)")
    p.add_argument("-n", "--count", type=int, default=0, help="exit after N messages")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S",
                   help="give up after S seconds (exit 1 if fewer than -n arrived)")
    p.add_argument("--raw", action="store_true", help="plain msgpack, no contract decoding")
    p.add_argument("--max-items", type=int, default=32,
                   help="print arrays up to this many elements whole (-1: always)")
    add_bus_arguments(p)
    p.set_defaults(func=_echo)

    p = sub.add_parser("hz", help="publication rate of the keys matching a key expression",
                       description=HZ_HELP, formatter_class=fmt)
    p.add_argument("key_expr", metavar="KEY_EXPR")
    p.add_argument("--robot", help="robot of a relative KEY_EXPR (default: every robot)")
    p.add_argument("--window", type=int, default=100, help="intervals per key (default 100)")
    p.add_argument("--period", type=float, default=1.0, help="print every S seconds")
    p.add_argument("-n", "--count", type=int, default=0,
                   help="exit after N messages in all")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="exit after S s")
    p.add_argument("--json", action="store_true", help="JSON lines")
    add_bus_arguments(p)
    p.set_defaults(func=_hz)


def _open(args):
    from shared.bus.zbus import ZenohBus

    return ZenohBus.open(config_from_args(args).bus)


def _ls(args) -> int:
    from services.inspect.live import list_services

    with _open(args) as bus:
        found = list_services(bus, args.robot, args.wait)
    now = time.time_ns()
    rows = [s.row(now) for s in found]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    if not rows:
        print("no service is alive on the bus", file=sys.stderr)
        return 1
    head = f"{'ROBOT':10s} {'SERVICE':10s} {'INSTANCE':14s} {'STATE':10s} {'MODEL':14s} " \
           f"{'UPTIME':>8s} {'BEAT':>6s}  COUNTERS"
    print(head)
    for r in rows:
        up = f"{r['uptime_s']:.0f}s" if r["uptime_s"] is not None else "-"
        beat = f"{r['heartbeat_age_s']:.1f}s" if r["heartbeat_age_s"] is not None else "-"
        counters = " ".join(f"{k}={v}" for k, v in sorted(r["counters"].items()))
        print(f"{r['robot']:10s} {r['service']:10s} {r['instance']:14s} {r['state']:10s} "
              f"{r['model_id'] or '-':14s} {up:>8s} {beat:>6s}  {counters}")
    return 0


def _deadline(seconds: float) -> float | None:
    return time.monotonic() + seconds if seconds > 0 else None


def _echo(args) -> int:
    from services.inspect.jsonview import message_json, raw_json
    from services.inspect.live import Tap, decode_sample, key_expr
    from shared.contract import ContractError

    expr = key_expr(args.key_expr, args.robot)
    seen = 0
    with _open(args) as bus:
        tap = Tap(bus, expr)
        for s in tap.samples(_deadline(args.timeout)):
            line = {"key": s.key, "received_ns": s.t_ns}
            try:
                if args.raw:
                    line["message"] = raw_json(s.payload, args.max_items)
                else:
                    line["message"] = message_json(decode_sample(s), args.max_items)
            except (ContractError, ValueError) as e:
                line["error"] = str(e)
                line["bytes"] = len(s.payload)
            print(json.dumps(line), flush=True)
            seen += 1
            if args.count and seen >= args.count:
                break
        tap.close()
    if args.count and seen < args.count:
        print(f"saguri echo: {seen} of {args.count} messages on {expr} within "
              f"{args.timeout:g} s", file=sys.stderr)
        return 1
    return 0


def _hz(args) -> int:
    from services.inspect.live import Rate, Tap, key_expr

    if args.window < 1 or args.period <= 0:
        raise UsageError("hz: --window must be >= 1 and --period > 0")
    expr = key_expr(args.key_expr, args.robot)
    rates: dict[str, Rate] = {}
    total = 0
    with _open(args) as bus:
        tap = Tap(bus, expr)
        next_print = time.monotonic() + args.period
        final = bool(args.count or args.duration)
        for s in tap.samples(_deadline(args.duration)):
            rates.setdefault(s.key, Rate(args.window)).add(s.t_ns, len(s.payload))
            total += 1
            if args.count and total >= args.count:
                break
            if not final and time.monotonic() >= next_print:
                _print_rates(rates, args.json)
                next_print = time.monotonic() + args.period
        tap.close()
    _print_rates(rates, args.json)
    if not rates:
        print(f"saguri hz: no message on {expr}", file=sys.stderr)
        return 1
    return 0


def _print_rates(rates, as_json: bool) -> None:
    for key in sorted(rates):
        st = rates[key].stats()
        if as_json:
            print(json.dumps({"key": key, **st}), flush=True)
        elif st["rate_hz"] is None:
            print(f"{key}: {st['count']} message(s), no rate yet", flush=True)
        else:
            print(f"{key}: {st['rate_hz']:.3f} Hz  (min {st['min_s']:.4f} s, max "
                  f"{st['max_s']:.4f} s, std {st['std_s']:.4f} s, window {st['window']}, "
                  f"{st['mean_bytes']} B/msg)", flush=True)

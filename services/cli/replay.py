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
to the run. Exit code: 0 when the replay reproduced the recording, 1 when it did not.
"""

from __future__ import annotations

import json
import sys
import time

from shared.config import ConfigError
from shared.recording import RunFileError, RunReader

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


def publish_run(bus, records, speed: float = 1.0, progress: bool = True) -> dict:
    """Publish each record's original bytes on its key, paced by its receive time."""
    from tqdm import tqdm

    if speed < 0:
        raise ValueError("speed must be >= 0")
    sent = skipped = 0
    t0_rec = t0 = None
    for r in tqdm(records, desc="replay", unit="msg", disable=not progress, file=sys.stderr):
        if not _on_contract(r.key):
            skipped += 1  # off-contract keys have no QoS to publish with
            continue
        if t0_rec is None:
            t0_rec, t0 = r.log_time_ns, time.monotonic()
        if speed > 0:
            wait = t0 + (r.log_time_ns - t0_rec) / 1e9 / speed - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        bus.publish(r.key, r.payload)
        sent += 1
    return {"sent": sent, "skipped": skipped,
            "seconds": 0.0 if t0 is None else time.monotonic() - t0}


def _on_contract(key: str) -> bool:
    from shared.contract import keys as k

    try:
        k.parse(key)
    except k.KeyExprError:
        return False
    return True


def _bus_mode(args, reader) -> int:
    from shared.bus.zbus import ZenohBus
    from shared.config import ServiceConfig, load_config

    cfg = load_config(ServiceConfig, args.config, [s for s in args.sets
                                                   if s.startswith("bus.")])
    cfg.bus.mode = "client"
    if args.connect:
        cfg.bus.connect = list(args.connect)
    cfg.bus.cfg += list(args.cfg)
    run_keys = {r.key for r in reader.records(args.keys or None) if _on_contract(r.key)}
    with ZenohBus.open(cfg.bus) as bus:
        unmatched = bus.wait_matching(sorted(run_keys), args.wait)
        if unmatched:
            _say(f"replay: no subscriber after {args.wait} s for: {', '.join(sorted(unmatched))}")
        out = publish_run(bus, reader.records(args.keys or None), args.speed)
    _say(f"replay: published {out['sent']} messages in {out['seconds']:.2f} s"
         + (f" ({out['skipped']} off-contract skipped)" if out["skipped"] else ""))
    return 0


def _evaluate(args, reader) -> int:
    from services.replay.evaluate import closed_loop, offline
    from services.replay.run import load_episodes, load_model, replay_config

    records = reader.read_all()
    cfg = replay_config(reader.meta, args.config, args.sets)
    episodes, bad = load_episodes(records)
    recorded_ids = {r.decode().model_id for r in records
                    if r.message_type == "Decision"} - {""}
    params, source = load_model(cfg, reader.models, args.model, recorded_ids)
    fn = offline if args.mode == "offline" else closed_loop
    report = fn(episodes, params, cfg, f"{params.model_id} ({source})")
    if bad:
        report.notes.append(f"{bad} recorded message(s) did not decode and were ignored")
    if reader.truncated:
        report.notes.append(reader.truncated)
    for line in report.lines():
        print(line)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({**report.__dict__, "ok": report.ok}, fh, indent=2, default=str)
    return 0 if report.ok else 1


def _run(args) -> int:
    if not args.mode and not args.to_rrd:
        _say("saguri replay: give --mode bus|closed-loop|offline and/or --to-rrd OUT.rrd")
        return 2
    try:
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
    except (RunFileError, ConfigError, ValueError) as e:
        _say(f"saguri replay: error: {e}")
        return 2

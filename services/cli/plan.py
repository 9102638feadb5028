"""`saguri plan`: ask a (remote) planner for the next sensing action.

    saguri plan --connect tcp/HOST:7447 --bag v=0,3,0,12,... [--bag h=FILE.csv] [--seed 0]

Each ``--bag MODALITY=COUNTS`` is a comma-separated row of counts or a CSV file holding one
row. Prints the next action, the IG table with standard errors and the expected remaining
divergence (``--json``: the reply as JSON). While no planner answers, or the one that does
is busy, it asks again until ``--timeout``: a planner replica that dies before replying is
replaced by a live one. If none answers within ``--timeout`` or the planner refuses the query
(``busy``: it cannot answer in time; try again later): one ``saguri: error:`` line saying
why, exit code 2.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from services.cli.parsing import positive_seconds
from shared.bus.args import add_bus_arguments, config_from_args
from shared.errors import UsageError
from shared.limits import POLICIES


def register(sub) -> None:
    p = sub.add_parser("plan", help="ask a planner (anywhere on the bus) for the next action",
                       description=__doc__)
    p.add_argument("--robot", help="robot key chunk (default: the robot of the only live "
                   "planner)")
    p.add_argument("--bag", action="append", default=[], metavar="MODALITY=COUNTS|FILE",
                   required=True, help="observed bag of features (repeatable)")
    p.add_argument("--policy", default="greedy", choices=POLICIES)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--step", type=int, default=1, help="decision step (seeds derive from it)")
    p.add_argument("--candidates", default=None, help="comma-separated actions to consider")
    p.add_argument("--samples", type=int, default=None, help="posterior samples K")
    p.add_argument("--timeout", type=positive_seconds, default=10.0,
                   help="seconds (default 10)")
    p.add_argument("--json", action="store_true", help="print the reply as JSON")
    add_bus_arguments(p)
    p.set_defaults(func=_run)


def parse_bag(item: str) -> tuple[str, np.ndarray]:
    name, sep, value = item.partition("=")
    if not sep or not name:
        raise UsageError(f"--bag {item!r}: expected MODALITY=COUNTS or MODALITY=FILE")
    text = Path(value).read_text() if Path(value).is_file() else value
    rows = [r for r in text.replace("\n", " ").replace(",", " ").split() if r]
    try:
        counts = np.array([int(x) for x in rows], dtype=np.int64)
    except ValueError:
        raise UsageError(f"--bag {name}: counts must be integers") from None
    if counts.size == 0 or np.any(counts < 0):
        raise UsageError(f"--bag {name}: needs non-negative integer counts")
    return name, counts


def _run(args) -> int:
    from services.inspect import query as q
    from shared.bus.zbus import ZenohBus

    cfg = config_from_args(args)
    obs = {}
    for name, counts in map(parse_bag, args.bag):
        if name in obs:
            raise UsageError(f"--bag {name}: given twice")
        obs[name] = counts
    cands = args.candidates.split(",") if args.candidates else None
    with ZenohBus.open(cfg.bus) as bus:
        robot = q.resolve_robot(bus, "planner", args.robot)
        reply = q.ask_plan(bus, robot, obs, args.timeout, args.policy, args.seed, args.step,
                           cands, args.samples)
    print(json.dumps(q.plan_json(reply)) if args.json else "\n".join(q.plan_lines(reply)))
    return 0

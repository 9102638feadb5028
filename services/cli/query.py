"""`saguri query posterior|model|plan`: ask the running system (parsing and printing; the
queries are in ``services.inspect.query``)."""

from __future__ import annotations

import argparse
import json

from shared.bus.args import add_bus_arguments, config_from_args
from shared.errors import UsageError
from shared.limits import POLICIES

HELP = """Ask the running system one question over the bus and print the answer.

  model       the model the inference service holds: id, categories, modalities with their
              vocabulary sizes, the action -> modality map
  posterior   the category posterior given --bag observations (none: the current episode's)
  plan        the next action for --bag observations (as `saguri plan`)

The robot is --robot, else the only robot whose serving service is alive.

examples:
  saguri query model
  saguri query posterior --bag v=0,0,4,0,0,11,0,0,0,2,0,0,0,0,9,0,0,0,0,0,0,30,0,0,1
  saguri query plan --bag v=FILE.csv --json
"""

SERVED_BY = {"model": "inference", "posterior": "inference", "plan": "planner"}


def register(sub) -> None:
    p = sub.add_parser("query", help="ask the running system: model, posterior or plan",
                       description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=sorted(SERVED_BY))
    p.add_argument("--robot", help="robot key chunk (default: the only live one)")
    p.add_argument("--bag", action="append", default=[], metavar="MODALITY=COUNTS|FILE",
                   help="observed bag of features (repeatable; posterior, plan)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--samples", type=int, default=None, help="posterior samples K")
    p.add_argument("--policy", default="greedy", choices=POLICIES,
                   help="plan: selection policy")
    p.add_argument("--candidates", default=None, help="plan: comma-separated actions")
    p.add_argument("--timeout", type=float, default=10.0, help="seconds (default 10)")
    p.add_argument("--json", action="store_true", help="print the reply as JSON")
    add_bus_arguments(p)
    p.set_defaults(func=_run)


def observation(items: list[str]) -> dict:
    from services.cli.plan import parse_bag

    obs = {}
    for name, counts in map(parse_bag, items):
        if name in obs:
            raise UsageError(f"--bag {name}: given twice")
        obs[name] = counts
    return obs


def _run(args) -> int:
    from services.inspect import query as q
    from shared.bus.zbus import ZenohBus

    obs = observation(args.bag)
    if args.what == "plan" and not obs:
        raise UsageError("query plan: give at least one --bag MODALITY=COUNTS")
    cfg = config_from_args(args)
    with ZenohBus.open(cfg.bus) as bus:  # a QueryError is one error line, exit code 2
        robot = q.resolve_robot(bus, SERVED_BY[args.what], args.robot)
        if args.what == "model":
            reply = q.ask_model(bus, robot, args.timeout)
            out, lines = q.model_json(reply), q.model_lines(reply)
        elif args.what == "posterior":
            reply = q.ask_posterior(bus, robot, obs, args.timeout, args.seed, args.samples)
            out, lines = q.posterior_json(reply), q.posterior_lines(reply)
        else:
            cands = args.candidates.split(",") if args.candidates else None
            reply = q.ask_plan(bus, robot, obs, args.timeout, args.policy, args.seed,
                               candidates=cands, n_samples=args.samples)
            out, lines = q.plan_json(reply), q.plan_lines(reply)
    print(json.dumps(out) if args.json else "\n".join(lines))
    return 0

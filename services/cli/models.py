"""`saguri models`: the models `saguri train` and `saguri demo` wrote, and which is latest."""

from __future__ import annotations

import argparse
import json
import sys

HELP = """List the trained models under the registry root ($SAGURI_MODELS, else .cache/saguri):
model id, world, date, categories (with their names) and directory; * marks `latest`, the
model `model.dir = "latest"` loads.

example:
  saguri models
  saguri models --json
"""


def register(sub) -> None:
    p = sub.add_parser("models", help="list the trained models (* = latest)", description=HELP,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="one JSON document")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from shared.models import list_models, root

    models = list_models()
    if args.json:
        print(json.dumps(models, indent=2))
        return 0
    if not models:
        print(f"no trained model under {root()} (run `saguri demo` or `saguri train --out DIR`)",
              file=sys.stderr)
        return 1
    for m in models:
        names = ", ".join(m["categories"]) or f"{m['n_categories']} categories"
        print(f"{'*' if m['latest'] else ' '} {m['model_id']:14s} {m['world']:9s} {m['date']}  "
              f"{m['path']}\n      categories: {names}")
    return 0

"""`saguri bench <name>`: benchmarks that print numbers (medians, ratios to anchors).

Each benchmark is a module under `services.bench` exposing `HELP`, `add_arguments(parser)`
and `run(args) -> int`. Benchmarks are never tests: they measure, they do not assert.
"""

from __future__ import annotations

import importlib

BENCHES = {
    "sim": "services.bench.sim",
    "model": "services.bench.model",
    "loop": "services.bench.loop",
    "record": "services.bench.record",
    "scale": "services.bench.scale",
    "faults": "services.bench.faults",
    # name: module
}


def register(sub) -> None:
    parser = sub.add_parser("bench", help="run a benchmark and print its numbers")
    bench_sub = parser.add_subparsers(dest="bench", metavar="BENCH", required=True)
    for name, module_name in BENCHES.items():
        module = importlib.import_module(module_name)
        p = bench_sub.add_parser(name, help=module.HELP)
        module.add_arguments(p)
        p.set_defaults(func=module.run)

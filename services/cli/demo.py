"""`saguri demo`: the whole agent on one machine, on objects it has never seen.

Trains a model (or reuses the one cached under ``--cache``, keyed by the training settings),
launches ``deploy/local.toml`` (router, features, inference, planner, recorder, viewer, sim
driver) with the real launcher, lets the sim driver run one active-perception episode per object
of the world's test split (MuJoCo: the 14 novel instances), and prints per object: the true
category,
the actions chosen in order with their information gain, the final posterior's top two (model
categories summed per reference category they stand for), whether the top one is right, and
the planner's time per decision; then accuracy and the mean number of actions.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import threading
import time
from pathlib import Path

from services.cli.train import add_train_arguments

REPO = Path(__file__).resolve().parents[2]


def register(sub) -> None:
    p = sub.add_parser("demo", help="train (or reuse) a model, launch the agent, run episodes on "
                       "novel objects, print the results", description=__doc__)
    add_train_arguments(p)
    p.set_defaults(world="mujoco", trials=3, chains=4, iters=150)
    p.add_argument("--spec", default=str(REPO / "deploy" / "local.toml"))
    p.add_argument("--cache", type=Path, default=Path(".cache/saguri"))
    p.add_argument("--retrain", action="store_true", help="ignore a cached model")
    p.add_argument("--objects", default="", help="comma-separated object ids (default: all)")
    p.add_argument("--policy", default="greedy")
    p.add_argument("--stop-threshold", type=float, default=0.1,
                   help="stop when the expected remaining divergence < this (nats; -1: off)")
    p.add_argument("--samples", type=int, default=1000, help="posterior samples K")
    p.add_argument("--episode-seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=600.0, help="seconds for all episodes")
    p.set_defaults(func=_run)


def cached_model(args) -> Path:
    from services.cli.train import train
    from shared.agentconfig import PARAMS_FILE, WorldConfig

    key = {"world": args.world, "data": args.data, "seed": args.seed, "trials": args.trials,
           "iters": args.iters, "chains": args.chains, "format": 1}
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    out = args.cache / f"model-{args.world}-{digest}"
    if (out / PARAMS_FILE).is_file() and (out / "train.json").is_file() and not args.retrain:
        print(f"demo: reusing the cached model {out}", file=sys.stderr)
        return out
    print(f"demo: training a model on the {args.world} world -> {out}", file=sys.stderr)
    train(out, WorldConfig(kind=args.world, data=args.data), args.seed, args.trials,
          args.iters, args.chains)
    return out


def _sets(args, model: Path, spec_services: list[str]) -> list[str]:
    wait = [s for s in spec_services if s not in ("router", "simdriver")] + ["observer"]
    sets = [f"model.dir={model.resolve()}", f'world.kind="{args.world}"', 'world.split=""',
            f"episode.seed={args.episode_seed}", f"inference.n_samples={args.samples}",
            f'planner.policy="{args.policy}"', f"planner.stop_threshold={args.stop_threshold}",
            "episode.wait_for=" + json.dumps(wait)]
    if args.data:
        sets.append(f"world.data={args.data}")
    if args.objects:
        sets.append("episode.objects=" + json.dumps(args.objects.split(",")))
    return sets


def _run(args) -> int:
    from services.demo.view import Collector, print_report
    from services.launcher import Launcher, LaunchError, load_spec
    from shared.bus.zbus import ZenohBus
    from shared.config import ConfigError

    t0 = time.perf_counter()
    model = cached_model(args)
    t_model = time.perf_counter() - t0
    meta = json.loads((model / "train.json").read_text())
    try:
        spec = load_spec(args.spec)
        spec = load_spec(args.spec, _sets(args, model, [p.service for p in spec.processes]))
    except ConfigError as e:
        print(f"demo: {e}", file=sys.stderr)
        return 2
    run_id = time.strftime("demo_%Y%m%dt%H%M%Sz", time.gmtime())
    os.environ["SAGURI_RUN_ID"] = run_id  # recorder/viewer name their files after it
    launcher = Launcher(spec)
    stop = threading.Event()
    collector = None
    try:
        launcher.start(stop)
        t_launch = time.perf_counter() - t0 - t_model
        supervisor = threading.Thread(target=launcher.supervise, args=(stop,), daemon=True)
        supervisor.start()
        with ZenohBus.open(launcher.bus_cfg) as bus:
            collector = Collector(bus, spec.robot)
            ok = collector.wait(args.timeout)
        t_run = time.perf_counter() - t0 - t_model - t_launch
    except LaunchError as e:
        print(f"demo: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        stop.set()
        launcher.stop()
    if collector is None or not collector.episodes:
        print("demo: no episode ran", file=sys.stderr)
        return 1
    print_report(collector, meta, timings={"model": t_model, "launch": t_launch,
                                           "episodes": t_run,
                                           "total": time.perf_counter() - t0})
    for f in sorted(Path("runs").glob(f"{run_id}.*")):
        print(f"run file: {f}")
    return 0 if ok else 1

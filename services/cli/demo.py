"""`saguri demo`: the whole agent on one machine, on objects it has never seen.

Trains a model (or reuses the one cached under ``--cache``, keyed by the training settings),
launches ``deploy/local.toml`` (router, features, inference, planner, recorder, viewer, sim
driver) with the real launcher, lets the sim driver run one active-perception episode per object
of the world's test split (MuJoCo: the 14 novel instances), and prints per object: the true
category, the actions chosen in order with their information gain, the final posterior's top
two (model categories summed per reference category they stand for), whether the top one is
right, and the planner's time per decision; then accuracy and the mean number of actions.

Quiet by default: progress bars (processes started, episodes ended, each out of its total),
then the table; every service's output goes to runs/<run-id>.log (named at the end, and in the
error when a service fails), and -v streams it as well.
"""

from __future__ import annotations

from pathlib import Path

from services.cli.train import add_train_arguments
from services.demo.run import DEFAULT_SPEC
from shared.limits import POLICIES


def register(sub) -> None:
    p = sub.add_parser("demo", help="train (or reuse) a model, launch the agent, run episodes on "
                       "novel objects, print the results", description=__doc__)
    add_train_arguments(p)
    p.set_defaults(world="mujoco", trials=3, chains=4, iters=150)
    p.add_argument("--spec", default=str(DEFAULT_SPEC))
    p.add_argument("--cache", type=Path, default=None,
                   help="where models are cached (default: the model registry, "
                   "$SAGURI_MODELS or .cache/saguri)")
    p.add_argument("--retrain", action="store_true", help="ignore a cached model")
    p.add_argument("--objects", default="", help="comma-separated object ids (default: all)")
    p.add_argument("--policy", default="greedy", choices=POLICIES)
    p.add_argument("--stop-threshold", type=float, default=0.01,
                   help="stop when the expected remaining divergence (the expected KL to the "
                   "final state) < this (nats; -1: off; default 0.01)")
    p.add_argument("--samples", type=int, default=1000, help="posterior samples K")
    p.add_argument("--episode-seed", type=int, default=0)
    p.add_argument("--timeout", type=float, default=600.0, help="seconds for all episodes")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="stream every service's log lines and command line (else progress "
                   "bars; the logs are always kept in runs/<run-id>.log)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from services.demo.run import EpisodeSettings, TrainSettings, run_demo

    train = TrainSettings(args.world, args.data, args.seed, args.trials, args.iters,
                          args.chains)
    episodes = EpisodeSettings(tuple(args.objects.split(",")) if args.objects else (),
                               args.policy, args.stop_threshold, args.samples,
                               args.episode_seed)
    from shared.models import root

    return run_demo(train, episodes, args.spec, args.cache or root(), args.retrain,
                    args.timeout, args.verbose)

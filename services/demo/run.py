"""The demo's steps: a trained model (cached under a key of the training settings), the
launch of a spec with the demo's overrides, and the run of every episode until the sim driver
reports it is done."""

from __future__ import annotations

import hashlib
import json
import os
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from services.launcher.spec import BUILT_IN

DEFAULT_SPEC = BUILT_IN / "local.toml"  # shipped in the package (deploy/local.toml links it)


@dataclass(frozen=True)
class TrainSettings:
    world: str = "mujoco"
    data: str = ""
    seed: int = 0
    trials: int = 3
    iters: int = 150
    chains: int = 4


@dataclass(frozen=True)
class EpisodeSettings:
    objects: tuple[str, ...] = ()  # () = every object of the test split
    policy: str = "greedy"
    stop_threshold: float = 0.01
    samples: int = 1000
    episode_seed: int = 0


def cached_model(train_settings: TrainSettings, cache: Path, retrain: bool = False) -> Path:
    """The model directory of `train_settings` under `cache`, trained first if absent."""
    from shared.agentconfig import PARAMS_FILE, WorldConfig
    from shared.models import set_latest
    from sim.training import train

    t = train_settings
    # format 2: the MuJoCo soft contact and the haptic descriptor (2 dims) changed; models cached
    # before hold codebooks of the old sensing.
    key = {"world": t.world, "data": t.data, "seed": t.seed, "trials": t.trials,
           "iters": t.iters, "chains": t.chains, "format": 2}
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:12]
    out = Path(cache) / f"model-{t.world}-{digest}"
    if (out / PARAMS_FILE).is_file() and (out / "train.json").is_file() and not retrain:
        print(f"demo: reusing the cached model {out}", file=sys.stderr)
    else:
        print(f"demo: training a model on the {t.world} world -> {out}", file=sys.stderr)
        train(out, WorldConfig(kind=t.world, data=t.data), seed=t.seed, trials=t.trials,
              iters=t.iters, chains=t.chains)
    set_latest(out)  # what model.dir = "latest" (deploy/config/local.toml) loads next
    return out


def overrides(t: TrainSettings, e: EpisodeSettings, model: Path,
              spec_services: list[str]) -> list[str]:
    """The ``--set`` overrides the demo gives every process of the spec."""
    wait = [s for s in spec_services if s not in ("router", "simdriver")] + ["observer"]
    sets = [f"model.dir={model.resolve()}", f'world.kind="{t.world}"', 'world.split=""',
            f"episode.seed={e.episode_seed}", f"inference.n_samples={e.samples}",
            f'planner.policy="{e.policy}"', f"planner.stop_threshold={e.stop_threshold}",
            "episode.wait_for=" + json.dumps(wait)]
    if t.data:
        sets.append(f"world.data={t.data}")
    if e.objects:
        sets.append("episode.objects=" + json.dumps(list(e.objects)))
    return sets


def run_demo(t: TrainSettings, e: EpisodeSettings, spec_path: str | Path, cache: Path,
             retrain: bool = False, timeout_s: float = 600.0, verbose: bool = False) -> int:
    """Train or reuse the model, launch the spec, run the episodes, print the report; the exit
    code (0: every episode ended by a decision; 1: some did not end, or ended abnormally). A
    bad spec or a process that does not start raises (its ``SaguriError``: one error line,
    exit code 2). The services' output goes to ``runs/<run-id>.log``, and also to stdout with
    ``verbose`` (else progress bars)."""
    from services.demo.progress import EpisodeBar, LaunchBar, episode_total
    from services.demo.view import Collector, print_report
    from services.launcher import Launcher, LaunchError, load_spec
    from shared.bus.zbus import ZenohBus

    t0 = time.perf_counter()
    model = cached_model(t, cache, retrain)
    t_model = time.perf_counter() - t0
    meta = json.loads((model / "train.json").read_text())
    spec = load_spec(spec_path)
    spec = load_spec(spec_path, overrides(t, e, model, [p.service for p in spec.processes]))
    run_id = time.strftime("demo_%Y%m%dt%H%M%Sz", time.gmtime())
    os.environ["SAGURI_RUN_ID"] = run_id  # recorder/viewer name their files after it
    total = episode_total(t.world, t.data, e.objects)
    log_path = Path("runs") / f"{run_id}.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    starting = LaunchBar(len(spec.processes), enabled=not verbose)
    launcher = Launcher(spec, verbose=verbose, log_file=log_path, echo=verbose,
                        on_ready=starting.ready)
    stop = threading.Event()
    collector = episodes = None
    try:
        try:
            launcher.start(stop)
        except LaunchError as err:
            raise LaunchError(f"{err}; the services' logs: {log_path}") from None
        finally:
            starting.close()
        t_launch = time.perf_counter() - t0 - t_model
        supervisor = threading.Thread(target=launcher.supervise, args=(stop,), daemon=True)
        supervisor.start()
        with ZenohBus.open(launcher.bus_cfg) as bus:
            episodes = EpisodeBar(bus, spec.robot, total, enabled=not verbose)
            collector = Collector(bus, spec.robot)
            ok = collector.wait(timeout_s)
            episodes.close()
        t_run = time.perf_counter() - t0 - t_model - t_launch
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
        if f != log_path:
            print(f"run file: {f}")
    print(f"service logs: {log_path}")
    abnormal = collector.abnormal()
    if abnormal:
        print(f"demo: {len(abnormal)} episode(s) ended abnormally: "
              + ", ".join(f"{n} ({why})" for n, why in abnormal), file=sys.stderr)
    return 0 if ok and not abnormal else 1

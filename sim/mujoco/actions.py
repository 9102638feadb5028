"""The MuJoCo primitives of the sensing actions, on a per-object scene.

`perform(scene, action, rng) -> RawObservation`; every call restarts the scene from its initial
state with seeded jitter, so observations depend only on (object, action, rng state). Each
primitive registers with `@primitive(action)` against an entry of the table of sensing actions
(``shared.contract.actions``), which gives its modality and duration.

- look  (2.0 s: the rig visits 4 viewpoints, 0.5 s each): `images` (4, 64, 64, 3) uint8 RGB.
  Jitter: object position (+-4 mm) and yaw, camera position (+-1 cm), light intensity
  (+-20 %), sensor noise (sigma 2 grey levels).
- grasp (3.0 s): approach at 1.5 N, squeeze ramp 1.5 -> 15 N, hold. `time` (100,) s,
  `finger_pos` (100, 2) m (each finger's pad distance from the hand axis, encoder noise 0.1 mm),
  `finger_force` (100, 2) N (pad touch sensors, noise 0.05 N + 1 %). A soft object gives by
  F / k at each pad (linear contact of its stiffness k, `sim.mujoco.scene.soft_contact`): the
  3000 N/m vinyl ball closes by ~9 mm between 1.5 and 15 N, a rigid object by < 1 mm.
- hit   (1.5 s): the striker hits the object at ~1 m/s; hammer-object contact impulses excite
  the object's modes, loose bells excite theirs. `audio` (24000,) float32, `sample_rate` () int64.
- shake (4.0 s): grasp, weld (grasp assist: the held object follows the hand rigidly), lift,
  shake vertically at ~3.5 Hz / 3 cm for 3 s, put down; bell-wall and bell-bell impacts from the
  physics are the sound. `audio` (64000,) float32, `sample_rate` () int64.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from shared.contract.actions import ACTIONS
from sim.mujoco import audio
from sim.mujoco.scene import STRIKER_X0, grasp_height
from sim.world import RawObservation, WorldError

Primitive = Callable[..., dict[str, np.ndarray]]   # (scene, rng) -> sensor arrays
#: action -> its MuJoCo primitive (what `MujocoWorld` can perform).
PRIMITIVES: dict[str, Primitive] = {}
N_HAPTIC = 100


def primitive(action: str) -> Callable[[Primitive], Primitive]:
    """Register the decorated function as the MuJoCo primitive of a registered action."""
    if action not in ACTIONS:
        raise WorldError(f"no sensing action {action!r} is registered "
                         f"(registered: {', '.join(ACTIONS)})")

    def register(fn: Primitive) -> Primitive:
        PRIMITIVES[action] = fn
        return fn
    return register


def duration(action: str) -> float:
    return ACTIONS[action].duration_s


def _reset(sc, rng: np.random.Generator) -> None:
    import mujoco
    m, d = sc.model, sc.data
    mujoco.mj_resetData(m, d)
    d.qpos[:] = sc.qpos_rest
    d.eq_active[:] = 0
    dx, dy = rng.uniform(-0.004, 0.004, size=2)
    yaw = rng.uniform(0, 2 * np.pi)
    for adr in sc.free_adr:          # object and bells move together
        d.qpos[adr:adr + 2] += (dx, dy)
    a = sc.free_adr[0]
    d.qpos[a + 3:a + 7] = (np.cos(yaw / 2), 0, 0, np.sin(yaw / 2))
    d.qpos[sc.jl] = d.qpos[sc.jr] = 0.075
    d.mocap_pos[0] = (0.0, 0.0, 1.0)
    mujoco.mj_forward(m, d)


def _close_force(t: float) -> float:
    if t < 0.1:
        return -2.0
    if t < 0.3:
        return 1.5
    return min(15.0, 1.5 + 13.5 * (t - 0.3) / 2.2)


def _impulses(sc, out: np.ndarray, k: int) -> None:
    """Store this step's contact forces of the striker and bells (sensor block) in out[k]."""
    out[k] = sc.data.sensordata[sc.contact_adr:sc.contact_adr + out.shape[1]]


def _to_impulses(sc, forces: np.ndarray) -> np.ndarray:
    """(n_steps, 3 * n_sources) forces -> (n_steps, n_sources) impulses (N s) per step."""
    n = forces.shape[0]
    return np.linalg.norm(forces.reshape(n, -1, 3), axis=2) * sc.dt


def _events(series: np.ndarray, dt: float, threshold: float = 1e-6):
    """Impact events of one source: (onset times s, impulses N s) of contiguous contact runs."""
    on = series > threshold
    start = on & ~np.concatenate(([False], on[:-1]))
    run = np.cumsum(start) * on
    impulses = np.bincount(run, weights=series)[1:]
    return np.flatnonzero(start) * dt, impulses


@primitive("look")
def look(sc, rng: np.random.Generator) -> dict[str, np.ndarray]:
    import mujoco
    _reset(sc, rng)
    m, d = sc.model, sc.data
    for _ in range(25):
        mujoco.mj_step(m, d)
    m.light_diffuse[:] = sc.light0 * rng.uniform(0.8, 1.2)
    m.vis.headlight.diffuse[:] = sc.head0 * rng.uniform(0.8, 1.2)
    m.cam_pos[:] = sc.cam0 + rng.uniform(-0.01, 0.01, size=sc.cam0.shape)
    mujoco.mj_forward(m, d)
    images = np.empty((len(sc.cameras), 64, 64, 3), np.uint8)
    r = sc.renderer()
    for i, cam in enumerate(sc.cameras):
        r.update_scene(d, camera=cam)
        img = r.render().astype(np.float64) + rng.normal(0, 2.0, size=(64, 64, 3))
        images[i] = np.clip(np.round(img), 0, 255).astype(np.uint8)
    m.light_diffuse[:] = sc.light0
    m.vis.headlight.diffuse[:] = sc.head0
    m.cam_pos[:] = sc.cam0
    return {"images": images}


@primitive("grasp")
def grasp(sc, rng: np.random.Generator) -> dict[str, np.ndarray]:
    import mujoco
    _reset(sc, rng)
    m, d = sc.model, sc.data
    jitter = rng.uniform(-0.002, 0.002, size=3)
    d.mocap_pos[0] = np.array([0.0, 0.0, grasp_height(sc.spec)]) + jitter
    n_steps = int(round(duration("grasp") / m.opt.timestep))
    every = n_steps // N_HAPTIC
    rec = np.empty((N_HAPTIC, 5))
    for k in range(n_steps):
        d.ctrl[:] = _close_force(d.time)
        mujoco.mj_step(m, d)
        if (k + 1) % every == 0:
            rec[(k + 1) // every - 1] = (d.time, d.qpos[sc.jl], d.qpos[sc.jr],
                                         d.sensordata[sc.touch_l], d.sensordata[sc.touch_r])
    pos = rec[:, 1:3] + rng.normal(0, 1e-4, size=(N_HAPTIC, 2))
    force = rec[:, 3:5] * (1 + rng.normal(0, 0.01, size=(N_HAPTIC, 2)))
    force += rng.normal(0, 0.05, size=(N_HAPTIC, 2))
    return {"time": rec[:, 0].copy(), "finger_pos": pos, "finger_force": np.maximum(force, 0.0)}


def _sound(sc, forces: np.ndarray, n_samples: int, rng: np.random.Generator) -> np.ndarray:
    dt = sc.model.opt.timestep
    series = _to_impulses(sc, forces)
    t_h, j_h = _events(series[:, 0], dt)
    bell_times, bell_imp = [], []
    for b in range(1, series.shape[1]):
        t_b, j_b = _events(series[:, b], dt)
        bell_times.append(t_b)
        bell_imp.append(j_b)
    object_ir = audio.object_ir(sc.spec, rng)
    sources = [(audio.impulse_train(t_h, j_h, n_samples), object_ir)]
    if bell_times:
        tb, jb = np.concatenate(bell_times), np.concatenate(bell_imp)
        train = audio.impulse_train(tb, jb, n_samples)
        sources += [(train, sc.bell_ir), (0.5 * train, object_ir)]
    return audio.render(sources, n_samples, rng)


@primitive("hit")
def hit(sc, rng: np.random.Generator) -> dict[str, np.ndarray]:
    import mujoco
    _reset(sc, rng)
    m, d = sc.model, sc.data
    gap = 0.012 + sc.spec.radius + rng.uniform(0.015, 0.025)
    d.qpos[sc.striker_q] = (d.qpos[sc.free_adr[0]] - gap) - STRIKER_X0
    d.qvel[sc.striker_v] = rng.uniform(0.9, 1.1)
    n_steps = int(round(duration("hit") / m.opt.timestep))
    series = np.zeros((n_steps, 3 * sc.n_sources))
    retracting = False
    for k in range(n_steps):
        mujoco.mj_step(m, d)
        _impulses(sc, series, k)
        if not retracting and k > 0 and series[k - 1, 0] != 0 and not np.any(series[k, :3]):
            d.qvel[sc.striker_v] = -0.5       # the striker pulls back after the impact
            retracting = True
    n_samples = int(duration("hit") * audio.SAMPLE_RATE)
    return {"audio": _sound(sc, series, n_samples, rng),
            "sample_rate": np.array(audio.SAMPLE_RATE, dtype=np.int64)}


@primitive("shake")
def shake(sc, rng: np.random.Generator) -> dict[str, np.ndarray]:
    import mujoco
    _reset(sc, rng)
    m, d = sc.model, sc.data
    base = np.array([0.0, 0.0, grasp_height(sc.spec)]) + rng.uniform(-0.002, 0.002, size=3)
    d.mocap_pos[0] = base
    freq, amp = rng.uniform(3.2, 3.8), rng.uniform(0.027, 0.033)
    n_steps = int(round(duration("shake") / m.opt.timestep))
    t = np.arange(n_steps) * m.opt.timestep
    lift = 0.06 * (np.clip((t - 0.3) / 0.3, 0, 1) - np.clip((t - 3.6) / 0.3, 0, 1))
    osc = np.where((t >= 0.6) & (t < 3.6), amp * np.sin(2 * np.pi * freq * (t - 0.6)), 0.0)
    hand = np.zeros((n_steps, 3)) + base
    hand[:, 2] += lift + osc
    force = np.where(t < 0.15, 1.5, 8.0)
    weld_step = int(round(0.3 / m.opt.timestep))
    series = np.zeros((n_steps, 3 * sc.n_sources))
    listen = sc.spec.n_bells > 0
    for k in range(n_steps):
        if k == weld_step:
            sc.set_weld()
        d.ctrl[:] = force[k]
        d.mocap_pos[0] = hand[k]
        mujoco.mj_step(m, d)
        if listen:
            _impulses(sc, series, k)
    series[:, :3] = 0.0   # the striker is parked; only bells sound here
    n_samples = int(duration("shake") * audio.SAMPLE_RATE)
    return {"audio": _sound(sc, series, n_samples, rng),
            "sample_rate": np.array(audio.SAMPLE_RATE, dtype=np.int64)}


def perform(sc, action: str, rng: np.random.Generator) -> RawObservation:
    data = PRIMITIVES[action](sc, rng)
    entry = ACTIONS[action]
    return RawObservation(object_id=sc.spec.object_id, action=action, modality=entry.modality,
                          duration_s=entry.duration_s, data=data)

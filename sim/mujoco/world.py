"""MujocoWorld: the object set in per-object MuJoCo scenes behind the World interface.

Splits: "training" and "test" hold the same 17 objects (a test observation is a second, freshly
jittered observation of a training object, as in the paper); "novel" holds the 14 unseen
instances. Object ids are "object01".."object17" and "novel01".."novel14".
Its actions are the registered sensing actions that have a MuJoCo primitive; shapes and units
of each action's data: see `sim.mujoco.actions`.
"""

from __future__ import annotations

import mujoco  # the package's __init__ (sim.mujoco.gl) has chosen the GL backend before this
import numpy as np

from sim.mujoco import actions as _actions
from sim.mujoco import audio, gl
from sim.mujoco.objects import BY_ID, SPLITS, ObjectSpec
from sim.mujoco.scene import VIEWS, build_mjcf
from sim.world import RawObservation, WorldError, check_action

IMAGE_SIZE = 64


class Scene:
    """One object's compiled model, its data and the indices the primitives need."""

    def __init__(self, spec: ObjectSpec) -> None:
        self.spec = spec
        self.model = m = mujoco.MjModel.from_xml_string(build_mjcf(spec))
        self.data = mujoco.MjData(m)
        self.jl = m.joint("finger_l").qposadr[0]
        self.jr = m.joint("finger_r").qposadr[0]
        self.striker_q = m.joint("striker").qposadr[0]
        self.striker_v = m.joint("striker").dofadr[0]
        names = ["object"] + [f"bell{b}" for b in range(spec.n_bells)]
        self.free_adr = [m.joint(n).qposadr[0] for n in names]
        self.touch_l = m.sensor("touch_l").adr[0]
        self.touch_r = m.sensor("touch_r").adr[0]
        self.n_sources = 1 + spec.n_bells
        self.contact_adr = int(m.sensor("c_hammer").adr[0])
        self.object_body = m.body("object").id
        self.hand_body = m.body("hand").id
        self.light0 = m.light_diffuse.copy()
        self.head0 = m.vis.headlight.diffuse.copy()
        self.cam0 = m.cam_pos.copy()
        self.cameras = tuple(f"view{k}" for k in range(len(VIEWS)))
        self.bell_ir = audio.bell_ir()
        self._renderer = None
        self.dt = m.opt.timestep
        self.qpos_rest = self._settle()

    def _settle(self, seconds: float = 0.6) -> np.ndarray:
        """Let the object and its bells come to rest once; every action starts from there."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.jl] = d.qpos[self.jr] = 0.075
        for _ in range(int(seconds / m.opt.timestep)):
            mujoco.mj_step(m, d)
        rest = m.qpos0.copy()
        for adr in self.free_adr:
            rest[adr:adr + 7] = d.qpos[adr:adr + 7]
        return rest

    def renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            r = mujoco.Renderer(self.model, IMAGE_SIZE, IMAGE_SIZE)
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                         mujoco.mjtRndFlag.mjRND_SKYBOX):
                r.scene.flags[flag] = 0
            self._renderer = r
        return self._renderer

    def set_weld(self) -> None:
        """Activate the hand-object weld at the current relative pose (grasp assist)."""
        m, d = self.model, self.data
        p1, q1 = d.xpos[self.hand_body], d.xquat[self.hand_body]
        p2, q2 = d.xpos[self.object_body], d.xquat[self.object_body]
        q1inv = np.empty(4)
        mujoco.mju_negQuat(q1inv, q1)
        rel_p = np.empty(3)
        mujoco.mju_rotVecQuat(rel_p, p2 - p1, q1inv)
        rel_q = np.empty(4)
        mujoco.mju_mulQuat(rel_q, q1inv, q2)
        m.eq_data[0, 0:3] = 0.0
        m.eq_data[0, 3:6] = rel_p
        m.eq_data[0, 6:10] = rel_q
        m.eq_data[0, 10] = 1.0
        d.eq_active[0] = 1

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class MujocoWorld:
    """The simulated robot's world. Scenes are compiled lazily and cached per object."""

    name = "mujoco"

    def __init__(self) -> None:
        entries = [a for a in _actions.ACTIONS.values() if a.name in _actions.PRIMITIVES]
        self.actions = tuple(a.name for a in entries)
        self.action_modality = {a.name: a.modality for a in entries}
        self.action_duration = {a.name: a.duration_s for a in entries}
        self._scenes: dict[str, Scene] = {}
        self.backend = gl.BACKEND

    def object_ids(self, split: str) -> list[str]:
        if split not in SPLITS:
            raise WorldError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
        return [o.object_id for o in SPLITS[split]]

    def spec(self, object_id: str) -> ObjectSpec:
        try:
            return BY_ID[object_id]
        except KeyError:
            raise WorldError(f"unknown object {object_id!r} in world 'mujoco'") from None

    def scene(self, object_id: str) -> Scene:
        if object_id not in self._scenes:
            self._scenes[object_id] = Scene(self.spec(object_id))
        return self._scenes[object_id]

    def perform(self, object_id: str, action: str,
                rng: np.random.Generator) -> RawObservation:
        check_action(self, action)
        return _actions.perform(self.scene(object_id), action, rng)

    def close(self) -> None:
        for sc in self._scenes.values():
            sc.close()
        self._scenes.clear()
